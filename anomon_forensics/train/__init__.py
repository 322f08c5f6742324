"""Training loops for both monitors, and the calibration that follows them."""
