"""Reading shape models and writing results."""
