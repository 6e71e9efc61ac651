"""The worker pool that flies in parallel: process and Ray backends, large results through files,
workers started and ended with their driver, the heap setting every entry point applies.
Imports the root only; flights and everything above use it.
"""
