# Constant acceleration, cruise, constant deceleration.
name: trapezoid
ramp: 0.25                 # fraction of each stage spent accelerating (and again decelerating), in (0, 0.5]
