# The paper's default: speed along each stage follows half a sine wave (zero at both ends).
name: sine
