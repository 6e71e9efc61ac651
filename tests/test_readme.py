"""The README's "Fly a lap from Python" block runs as written and flies the lap."""

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def test_the_readme_flies_a_lap_in_ten_lines():
    text = README.read_text()
    head = text.index("**Fly a lap from Python**")
    block = re.search(r"```python\n(.*?)```", text[head:], re.S).group(1)
    assert len([ln for ln in block.splitlines() if ln.strip()]) <= 14, "about ten lines"
    out = io.StringIO()
    scope: dict = {}
    with contextlib.redirect_stdout(out):
        exec(compile(block, "README.md", "exec"), scope)  # noqa: S102 - our own README's example
    ep = scope["episode"]
    assert ep.success and ep.gates_passed == 10
    gates, success, lap_time = out.getvalue().split()
    assert gates == "10" and success == "True" and 10.0 < float(lap_time) < 13.0
