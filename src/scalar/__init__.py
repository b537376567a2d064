"""scalar: SCALAR (LLM-proposed, RL-trained, composable skills) for Craftax in JAX."""

__version__ = "0.1.0"
