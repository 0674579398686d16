"""Independent plain-NumPy reference implementations, for tests and benchmarks."""
