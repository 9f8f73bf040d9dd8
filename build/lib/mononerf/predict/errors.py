"""The one error type of prediction."""


class PredictError(ValueError):
    """Unusable input: the message is one line naming the input and the problem."""
