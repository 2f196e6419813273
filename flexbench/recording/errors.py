"""The one error every flexbench dataset reader raises for bad input."""


class DatasetError(ValueError):
    """A recording or dataset file is unreadable, damaged or not what flexbench expects; the message names the
    file and the problem in one line."""
