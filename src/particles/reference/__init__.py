"""Direct NumPy evaluations of the device kernels' formulas, for testing them."""
