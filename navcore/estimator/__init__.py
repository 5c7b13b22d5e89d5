"""State estimation front end and back end: KLT tracker, range-VIO, keyframes, bundle adjustment."""
