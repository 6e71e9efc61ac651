"""The drone's state from its sensors: the error-state EKF over the IMU and a pose sensor, and the
map localiser that corrects a dead-reckoned position with gate measurements against the known track.
Imports sim (the sensors it reads, tracks), vision and the root; control and above import it.
"""
