"""Pictures of flights: the top-down and altitude plots, FPV videos with overlays, Rerun recordings.
Imports sim, vision (overlays), control (the recording's expert commands) and the root; learning,
study and apps use it.
It draws; it never flies (the recording solves the MPC at recorded states, nothing more).
"""
