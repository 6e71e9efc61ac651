"""``python -m bulletrace <command> …``: the console script (:func:`bulletrace.commands.main`)."""

import sys

from bulletrace.commands import main

sys.exit(main())
