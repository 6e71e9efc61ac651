"""Flights: the one rollout loop, its episodes' writers and workers, lap selection and start
perturbations, the expert's collection, a policy's flights, and the gymnasium environment.
Imports sim, trajectory, vision, control and the root; learning, evaluation and above import it.
"""
