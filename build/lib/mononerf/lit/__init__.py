"""Lightning wrappers: the training module and callbacks."""
