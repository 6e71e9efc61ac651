"""The attention front end: the pilot gaze model and its attention maps, the network, its data,
training, evaluation (Table 1), augmentation and the fast encoder at flight time.
Imports vision's shared parts (resnet, inference, metrics), sim and the root; control and above import it.
"""
