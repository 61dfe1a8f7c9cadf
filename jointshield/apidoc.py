"""The API reference, ``docs/api.md``, written from the docstrings of the public names.

``python -m jointshield.apidoc docs/api.md`` rewrites it; a test checks that the committed file
is what this module writes today. In an interpreter, ``help(jointshield.Shield)`` shows the
same text.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["MODULES", "api_markdown", "main"]

#: The modules whose ``__all__`` the reference covers, in its order.
MODULES = ("jointshield", "jointshield.hardware", "jointshield.viz")


def _signature(obj: object) -> str:
    try:
        return str(inspect.signature(obj))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return ""


def _entry(module: str, name: str, obj: object) -> list[str]:
    """The Markdown of one public name: a heading, its signature and its docstring."""
    kind = "class" if inspect.isclass(obj) else "function" if callable(obj) else "constant"
    lines = [f"### `{module}.{name}`", ""]
    if kind != "constant":
        lines += ["```python", f"{kind if kind == 'class' else 'def'} {name}{_signature(obj)}", "```", ""]
        doc = inspect.getdoc(obj) or "(no docstring)"
        lines += ["```text", doc, "```", ""]
    else:
        lines += [f"A constant of type `{type(obj).__name__}`.", ""]
    if inspect.isclass(obj):
        for attr, member in sorted(vars(obj).items()):
            if attr.startswith("_") or not (inspect.isfunction(member) or isinstance(member, (classmethod, property))):
                continue
            target = member.fget if isinstance(member, property) else getattr(obj, attr)
            sig = "" if isinstance(member, property) else _signature(target)
            first = (inspect.getdoc(target) or "").split("\n\n")[0].replace("\n", " ")
            lines.append(f"- `{attr}{sig}`: {first}" if first else f"- `{attr}{sig}`")
        lines.append("")
    return lines


def api_markdown() -> str:
    """The text of ``docs/api.md``: every name of :data:`MODULES`' ``__all__``, with its docstring."""
    out = [
        "# API reference",
        "",
        "Written by `python -m jointshield.apidoc docs/api.md` from the docstrings; "
        "`help(jointshield.<name>)` shows the same text in an interpreter.",
        "",
    ]
    for module in MODULES:
        mod = importlib.import_module(module)
        out += [f"## `{module}`", "", (inspect.getdoc(mod) or "").split("\n\n")[0], ""]
        for name in mod.__all__:
            out += _entry(module, name, getattr(mod, name))
    return "\n".join(out).rstrip() + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Write the reference to the path given (default ``docs/api.md``); returns 0."""
    args = list(sys.argv[1:] if argv is None else argv)
    path = Path(args[0] if args else "docs/api.md")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(api_markdown(), encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
