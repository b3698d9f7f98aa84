"""``KEY=VALUE`` command-line options whose values are Python literals (the scripts' ``--set-kw``,
``--cost-kw``, ``--a`` / ``--b``): one parser, one error message."""
from __future__ import annotations

import ast
import sys


def parse_kw(items, prog: str, option: str) -> dict:
    """``{KEY: literal}`` from strings ``KEY=VALUE``; exits with one line naming ``prog``,
    ``option`` and the item when a value is not a Python literal."""
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            sys.exit(f"{prog}: {option} {item!r}: the value is not a Python literal")
    return out
