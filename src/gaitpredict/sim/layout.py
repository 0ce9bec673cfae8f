"""Where the simulator's sensors sit in MuJoCo's ``sensordata`` (the order ``skeleton.build_mjcf``
writes them in; ``tests/sim/test_layout.py`` checks every column against the model's sensors by name)."""

#: found, fx, fy, fz per foot: the net force of the foot on the floor (world frame).
SENS_GRF = {"r": 0, "l": 4}
SENS_VERTICAL = [SENS_GRF["r"] + 2, SENS_GRF["l"] + 2]  # vertical (world y) force columns
SENS_FALL_START = 8
SENS_FALL = slice(8, 14)
SENS_LEGS = 14
#: The 3-D ground force per foot (right, left; columns fx, fy, fz of the contact sensors above).
SENS_FORCE = [[SENS_GRF[f] + 1 + k for k in range(3)] for f in "rl"]
