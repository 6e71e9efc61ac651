"""Plain-text and Markdown tables for the terminal and for result files."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bulletrace.files import read_json, write_text_atomic

__all__ = ["record_settings", "settings_diff", "table", "write_text_atomic"]


def settings_diff(old: dict[str, Any], new: dict[str, Any], limit: int = 4) -> str:
    """'field: old -> new; ...' for the top-level fields that differ ('' when none do)."""
    keys = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    return "; ".join(f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in keys[:limit])


def record_settings(path: str | Path, settings: dict[str, Any], what: str,
                    defaults: dict[str, Any] | None = None) -> None:
    """Write a folder's settings file, or refuse a folder whose file holds other settings.

    ``defaults``: values of fields that an older settings file may lack. Raises ValueError
    naming the folder, ``what`` it holds and the fields that differ.
    """
    import json


    path = Path(path)
    if path.exists():
        old = {**(defaults or {}), **read_json(path, f"the settings of a folder holding {what}")}
        diff = settings_diff(old, settings)
        if diff:
            raise ValueError(f"{path.parent}: holds {what} with other settings ({diff}); "
                             "use another --out or the same settings")
    else:
        held = results_in(path.parent)
        if held:  # results whose settings are unknown: resuming would mix them with these
            raise ValueError(f"{path.parent}: holds results ({held}) but no {path.name}, so the settings they "
                             f"were made with are unknown; use another --out, or restore its {path.name}")
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(settings, indent=1))


#: What makes a folder a results folder (episode files and their index, checkpoints, result tables).
RESULT_PATTERNS = ("*.h5", "index.json", "results.json", "summary.json", "report.json", "log.json", "*.pt",
                   "flights")


def results_in(folder: Path) -> str:
    """The first few result files (:data:`RESULT_PATTERNS`) directly in ``folder``, as text ('' when none)."""
    if not folder.is_dir():
        return ""
    found = sorted({p.name for pattern in RESULT_PATTERNS for p in folder.glob(pattern)})
    return ", ".join(found[:3]) + (" ..." if len(found) > 3 else "")


def _fmt(v: Any, digits: int) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def table(rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None, digits: int = 3,
          markdown: bool = False) -> str:
    """Rows of dicts as an aligned text table (or a Markdown table)."""
    if not rows:
        return "(no rows)"
    cols = list(columns or rows[0].keys())
    cells = [[_fmt(r.get(c), digits) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    if markdown:
        head = "| " + " | ".join(c.ljust(w) for c, w in zip(cols, widths)) + " |"
        sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
        body = ["| " + " | ".join(v.ljust(w) for v, w in zip(row, widths)) + " |" for row in cells]
        return "\n".join([head, sep, *body])
    head = "  ".join(c.rjust(w) for c, w in zip(cols, widths))
    sep = "  ".join("-" * w for w in widths)
    body = ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in cells]
    return "\n".join([head, sep, *body])
