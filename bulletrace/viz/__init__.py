"""Pictures of flights: the top-down and altitude plots, FPV videos with overlays.
Imports sim, vision (overlays) and the root; flights, learning, evaluation, study, apps use it.
It draws; it never flies.
"""
