import os
import tempfile

# Generated textures go to a per-session cache so tests never depend on a user's cache.
os.environ.setdefault("BULLETRACE_CACHE", os.path.join(tempfile.gettempdir(), "bulletrace-test-cache"))
