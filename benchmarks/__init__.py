"""Benchmark commands that compose the env, the estimators and the controllers, and score them."""
