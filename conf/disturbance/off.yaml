scale: 0.0
