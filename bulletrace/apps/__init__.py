"""What the command-line tools run: the shared CLI helpers, the demo and versus race, fly, the
benchmarks and the soak test. tools/*.py only parse arguments and call these.
Imports anything below; nothing in bulletrace imports it.
"""
