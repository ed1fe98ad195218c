# Constant speed along each stage (frames equally spaced in arc length).
name: constant
