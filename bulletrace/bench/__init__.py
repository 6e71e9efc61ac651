"""Speed figures: the benchmark suite (``bulletrace bench``, JSON out) and its parts, the
process-vs-Ray comparison and the memory soak.
The top of the stages beside study: imports anything below; only commands import it.
"""
