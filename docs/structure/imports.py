"""Counts bulletrace's internal imports at a module's top and inside functions (an ad hoc record of
the structure work; run from the checkout: python docs/structure/imports.py). An import inside a
function whose block is headed by the comment "heavy ... for a command's start" is counted apart:
it stays there so that a command's --help and argument errors answer without torch and PyBullet.
"""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2] / "bulletrace"
top = inner = heavy = 0


def visit(node: ast.AST, depth: int, lines: list[str]) -> None:
    """Count the bulletrace imports under ``node`` (``depth``: functions it lies in)."""
    global top, inner, heavy
    for ch in ast.iter_child_nodes(node):
        if isinstance(ch, (ast.Import, ast.ImportFrom)):
            mods = [a.name for a in ch.names] if isinstance(ch, ast.Import) else [ch.module or ""]
            if any(m.startswith("bulletrace") for m in mods):
                if not depth:
                    top += 1
                    continue
                inner += 1
                k = ch.lineno - 2
                while k >= 0 and lines[k].strip().startswith(("from bulletrace", "import bulletrace")):
                    k -= 1
                heavy += "heavy" in lines[k] and "command's start" in lines[k]
        visit(ch, depth + isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef)), lines)


for f in sorted(ROOT.rglob("*.py")):
    visit(ast.parse(f.read_text()), 0, f.read_text().split("\n"))
total = top + inner
print(f"{total} internal imports: {top} at the top, {inner} inside functions ({100 * inner / total:.1f} %), "
      f"{heavy} of them marked heavy for a command's start; the others: {inner - heavy} "
      f"({100 * (inner - heavy) / total:.1f} %)")
