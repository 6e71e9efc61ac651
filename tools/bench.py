"""The one shim left in tools/: ``python tools/<name>.py …`` runs ``bulletrace <name> …`` from a
checkout without an install (this file is ``bench``: the speed figures, JSON out). Every command
is ``bulletrace <command>`` (the console script) or ``python -m bulletrace <command>``.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the checkout's bulletrace

from bulletrace.commands import run  # noqa: E402

if __name__ == "__main__":
    name = Path(__file__).stem.replace("_", "-")
    sys.exit(run(name, sys.argv[1:], prog=f"{Path(__file__).name}"))
