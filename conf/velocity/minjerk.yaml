# Minimum-jerk (quintic) progress 10u^3 - 15u^4 + 6u^5.
name: minjerk
