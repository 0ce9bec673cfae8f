import numpy as np


def test_search_starts_from_the_braced_reference():
    from gaitpredict.predict.evaluate import ScenarioConfig, load_reference, space_of, start_vector
    from gaitpredict.sim.simulator import SimConfig

    cfg = ScenarioConfig()
    assert cfg.sim.knee_brace_deg == 20.0
    curves = space_of(cfg).apply(load_reference(cfg.reference), start_vector(cfg))
    knee = curves.evaluate(np.linspace(0, 1, 400))[0][:, curves.coordinate_names.index("knee_angle_r")]
    assert np.degrees(-knee.min()) <= 20.0 + 1e-9
    assert not start_vector(ScenarioConfig(sim=SimConfig(knee_brace_deg=None))).any()
