"""Learning a controller: DAgger against the MPC expert and the samples it trains on.
Its flights come from flights/ (one rollout loop), its networks from control/dda.
Imports flights, control, vision, viz and the root; evaluation and study import it.
"""
