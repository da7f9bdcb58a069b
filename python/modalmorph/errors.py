"""Exceptions raised by ModalMorph."""


class ModalMorphError(ValueError):
    """Bad input or parameters: the message names the problem and the fix.

    Subclasses :class:`ValueError`, so callers that already catch ``ValueError`` keep working.
    """


class ModalMorphWarning(UserWarning):
    """A result was produced but is suspect (e.g. frames that fold); the message says how."""
