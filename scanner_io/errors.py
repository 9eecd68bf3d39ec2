"""Errors that mean "the input is wrong", as opposed to a bug.

The command line turns an :class:`InputError` into exit code 2 and a one-line ``error: ...`` message
(DESIGN §5), so raise it with a message a technician can act on.
"""


class InputError(ValueError):
    """The user's input (file, option, measurement) cannot be processed as given."""
