"""The paper's study as stages: the pipeline (reproduce), the report from stored results, the
results readers and the shipped models' cards.
Imports evaluation, learning, flights, viz and below; only apps and tools import it.
"""
