import numpy as np
import pytest


def test_search_starts_from_the_braced_reference():
    import dataclasses

    from gaitpredict.predict.evaluate import ScenarioConfig, load_reference, start_vector
    from gaitpredict.sim.condition import STOP_MARGIN_DEG
    from gaitpredict.sim.config import SimConfig

    cfg = ScenarioConfig()
    assert cfg.sim.condition.limits_deg() == {"knee_angle_r": (-20.0, np.inf)}
    curves = cfg.space.apply(load_reference(cfg.reference), start_vector(cfg))
    knee = curves.evaluate(np.linspace(0, 1, 400))[0][:, curves.coordinate_names.index("knee_angle_r")]
    assert np.degrees(-knee.min()) <= 20.0 - STOP_MARGIN_DEG + 1e-9  # clipped where the stop engages
    assert np.degrees(-knee.min()) > 19.0 - STOP_MARGIN_DEG  # not further
    assert not start_vector(ScenarioConfig(sim=SimConfig())).any()
    assert not start_vector(dataclasses.replace(cfg, start="reference")).any()


def test_flight_and_grf_peak_terms_score_only_beyond_their_limits():
    from gaitpredict.predict.objective import flight, grf_peak
    from tests.sim.test_realism import synthetic_walk

    walking, hopping = synthetic_walk(stance=0.6), synthetic_walk(stance=0.4, peak_bw=2.5)
    assert flight(walking) == 0.0 and grf_peak(walking) == 0.0
    assert flight(hopping) == pytest.approx(20.0 - 0.5, abs=0.5)  # 20 % of every cycle in the air
    assert grf_peak(hopping) == pytest.approx(2.5 - 1.6, abs=0.1)


def test_onsets_term_counts_what_realism_counts():
    from gaitpredict.predict.objective import onsets
    from gaitpredict.sim import realism
    from tests.sim.test_realism import synthetic_walk

    assert onsets(synthetic_walk()) == 0.0  # one contact per foot per cycle
    bouncing = synthetic_walk(bounce=True)  # both feet: a second onset in every stance
    rows = realism.cycle_measures(bouncing)[-5:]
    extra = np.mean([[r["onsets_r"] - 1, r["onsets_l"] - 1] for r in rows])
    assert extra > 0.5 and onsets(bouncing, last=5) == pytest.approx(extra)
    assert onsets(bouncing, last=5, tolerance=0.5) == pytest.approx(extra - 0.5)
