"""The one exception type for a user's mistake: the CLI prints it as one line, no traceback."""


class UserError(Exception):
    """Bad input named precisely (a file, a field, a value); shown to the user as one line.
    Library code names values and parameters, never command-line flags."""


class OutputExists(UserError):
    """An output file exists and overwriting it was not asked for; the CLI adds how to ask."""
