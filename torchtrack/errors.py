"""One error type for bad input, so the CLI can print it as one line and exit non-zero."""
import json
from pathlib import Path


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


def read_json(path, what: str = "JSON"):
    """Parse a JSON file; a missing file, undecodable text or bad JSON raise ``InputError``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} file not found", path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON ({e.msg}, line {e.lineno})", path) from None
    except UnicodeDecodeError:
        raise InputError("not a text file", path) from None


def read_image(path, what: str = "image"):
    """Read a BGR uint8 image file; a missing or undecodable file raises ``InputError`` naming it."""
    import cv2
    path = Path(path)
    if not path.is_file():
        raise InputError(f"no such {what}", path)
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"cannot read the {what} (not an image OpenCV decodes)", path)
    return img
