# No disturbance: eta of (3.7) x 0.   python -m jilc disturbance=off
scale: 0.0
