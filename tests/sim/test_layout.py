"""The sensor columns the simulator reads agree with the model's sensors, found by name."""

from gaitpredict.model import skeleton
from gaitpredict.model.skeleton import BodyChanges
from gaitpredict.sim import layout


def test_sensor_columns_match_the_sensors_by_name():
    for changes in (BodyChanges(), BodyChanges(soles_m=(0.0, 0.02), masses=(("tibia_r", 2.0, None),))):
        m = skeleton.load_model(skeleton.ModelConfig(), changes)
        for side in "rl":
            s = m.sensor(f"grf_{side}")
            assert (s.adr[0], s.dim[0]) == (layout.SENS_GRF[side], 4)  # found, fx, fy, fz
            assert layout.SENS_VERTICAL["rl".index(side)] == s.adr[0] + 2
            assert layout.SENS_FORCE["rl".index(side)] == [s.adr[0] + 1, s.adr[0] + 2, s.adr[0] + 3]
        fall = [m.sensor(f"fall_{b}").adr[0] for b in ("pelvis", "femur_r", "tibia_r", "femur_l", "tibia_l", "upper")]
        assert fall == list(range(layout.SENS_FALL.start, layout.SENS_FALL.stop)) and fall[0] == layout.SENS_FALL_START
        assert m.sensor("legs").adr[0] == layout.SENS_LEGS
