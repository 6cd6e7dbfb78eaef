import postgrasp as pg
from postgrasp.plots import episode_figure, figure_png


def test_figures_have_four_labelled_panels():
    for task, target in (("tilt", [20.0]), ("2d", [15.0, -8.0])):
        cfg = pg.paper_config(task)
        ep = pg.run_episode(pg.Planner(cfg), pg.TablePlant(cfg), target, seed=0)
        fig = episode_figure(ep, cfg)
        axes = fig.axes
        assert len(axes) == 4
        for ax in axes:
            assert ax.get_xlabel() and ax.get_ylabel() and "(" in ax.get_title()
            assert "°" in ax.get_ylabel() or "action" in ax.get_ylabel()
        assert figure_png(ep, cfg)[:4] == b"\x89PNG"
