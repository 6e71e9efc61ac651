"""Visual front ends: VINS-Mono-style feature tracks, the pilot gaze model and attention maps, the
attention network (data, training, evaluation, where its frozen encoder runs), GateNet and the map
localiser, what the rollout runs on every frame, overlays.
Imports sim and the root (the episode dataset included); control and above import it.
"""
