"""Measuring controllers: the closed-loop protocol (success, Wilson intervals, offline errors),
generalisation to random tracks and the estimate, the position probe, the estimator check.
Imports flights, control, trajectory, sim and the root; study and apps import it.
"""
