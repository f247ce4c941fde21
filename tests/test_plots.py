"""Paper-style figures (cf. Fig. 3) from real closed loops of the compiled controllers."""
from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np
import pytest

from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.plots import figure, save_figure
from nhmpc_codegen.run.sim import main as sim_main
from nhmpc_codegen.run.sim import plot_run

from test_closed_loop import built, run  # noqa: F401  (session fixture and cached closed loops)

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_figure_of_each_example[unicycle]',
)


@pytest.fixture(scope="session")
def backend():
    """The figures are plumbing: one backend (the closed loops themselves run for both)."""
    return "ipopt"

SCENARIOS = {
    "unicycle": ([0, 0, 0], 15.0),
    "kinematic_car": ([0, 0.2, 0, 0], 15.0),
    "one_trailer": ([0, 0.3, 0, 0], 20.0),
    "two_trailers": ([-0.4, 0.2, 0, 0, 0], 15.0),
}


def closed_loop_run(outdir, x0, duration):
    res = run(outdir, x0, duration)
    with Controller(outdir) as c:
        return plot_run(res, c)


def assert_nonempty_png(path):
    img = mpimg.imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 300
    rgb = img[..., :3]
    # a real picture: many distinct colours, not a blank canvas
    assert np.std(rgb) > 0.05
    assert len(np.unique((rgb * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_figure_of_each_example(built, tmp_path, name):  # noqa: F811
    x0, duration = SCENARIOS[name]
    r = closed_loop_run(built(name), x0, duration)
    fig = figure(r)
    # (a) plane, (b) value, (c) inputs, (d) solve time + its iterations twin axis
    assert len(fig.axes) == 5
    ax_path, ax_val = fig.axes[0], fig.axes[1]
    assert ax_val.get_yscale() == "log"
    assert len(ax_path.patches) >= 5          # vehicle outlines at >= 5 instants
    out = tmp_path / f"{name}.png"
    save_figure(r, out)
    assert_nonempty_png(out)


def test_compare_and_animation_through_cli(built, tmp_path):  # noqa: F811
    png, gif = tmp_path / "car.png", tmp_path / "car.gif"
    code = sim_main([str(built("kinematic_car")), "--x0", "0,0.2,0,0", "--duration", "3",
                     "--max-time", "10", "--compare", str(built("kinematic_car", "quadratic")),
                     "--plot", str(png), "--animate", str(gif)])
    assert code == 0
    assert_nonempty_png(png)
    assert gif.stat().st_size > 10_000


def test_plot_to_missing_directory_is_a_clear_error(built, tmp_path, capsys):  # noqa: F811
    code = sim_main([str(built("unicycle")), "--x0", "0,0,0", "--duration", "1",
                     "--plot", str(tmp_path / "nope" / "f.png")])
    assert code == 2
    assert capsys.readouterr().err.startswith("error: --plot:")
