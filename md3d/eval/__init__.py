"""Evaluation: PSNR / SSIM / FVD / trajectory error, trackers, and the results report."""
