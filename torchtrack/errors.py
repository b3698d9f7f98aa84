"""One error type for bad input, so the CLI can print it as one line and exit non-zero."""


class InputError(ValueError):
    """Bad user input: a missing or malformed file, a bad value, an unknown name.

    The message names the file (when there is one), the field and the offending value.
    """

    def __init__(self, message: str, path=None, field: str | None = None):
        where = []
        if path is not None:
            where.append(str(path))
        if field:
            where.append(f"field '{field}'")
        super().__init__(": ".join(where + [message]) if where else message)
