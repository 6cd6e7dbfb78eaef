import numpy as np
import pytest

import postgrasp as pg
from postgrasp.episode import Episode


def test_metrics_by_hand():
    cfg = pg.paper_config("2d")
    ep = Episode(
        target=np.array([3.0, 4.0]),
        poses=np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]),
        motors=np.full((3, 5), 45.0),
        actions=np.array([7, 7, 2, 7]),
        costs=np.zeros(4),
        terms=np.zeros((4, 5)),
        latencies=np.zeros(4),
        success=True,
        reason="success",
        threshold=1.5,
        sigma=cfg.actions.sigma,
    )
    m = pg.episode_metrics(ep)
    assert m.final_error == 0.0
    assert m.average_error == pytest.approx((5 + 4 + 0) / 3)
    assert m.steps == 4
    assert m.action_energy == 2 + 2 + 1 + 2
    assert m.switches == 2
    assert m.success
