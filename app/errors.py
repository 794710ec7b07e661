"""The one error type the application layer raises to its callers (operators, batch)."""


class SignGenError(Exception):
    """A user-facing problem: the message says what is wrong and what to do; nothing changed."""
