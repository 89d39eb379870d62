"""The one exception type for user mistakes (bad scenario, bad file, bad argument).

The command line turns it into a one-line message and exit code 2, without a traceback;
anything else that escapes is a bug and keeps its traceback.
"""


class RamoInputError(ValueError):
    """Input from the user (a file, a field, an argument) is not what was expected.

    The message names the field or file and says what was expected.
    """
