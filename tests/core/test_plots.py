"""The pictures are produced and carry content for the paper case and a sweep."""

import json

import matplotlib.image
import numpy as np
import pytest

from vibsep_core import cli, plots, sweep


def _assert_picture(path, min_width=600):
    image = matplotlib.image.imread(path)
    height, width = image.shape[:2]
    assert width >= min_width and height >= 400, (path, image.shape)
    gray = image[..., :3].mean(axis=2)
    # Mostly white paper with dark lines and text: the variance of a blank page is 0.
    assert gray.std() > 0.05, path
    assert (gray < 0.5).mean() > 0.002, path


@pytest.fixture(scope="module")
def paper_pictures(tmp_path_factory, paper_runs):
    return plots.plot_run(paper_runs["exact"], tmp_path_factory.mktemp("plots"))


def test_run_pictures_are_written_with_content(paper_pictures):
    names = sorted(path.name for path in paper_pictures)
    assert names == ["frf.png", "sifting.png", "spectra.png", "time_history.png"]
    for path in paper_pictures:
        assert path.stat().st_size > 20_000
        _assert_picture(path)


@pytest.mark.parametrize("vary", [["y_d=0.004:0.012:3"], ["y_d=0.004:0.012:3", "beta=0:0.6:2"]])
def test_sweep_map_from_the_command_line(tmp_path, capsys, vary):
    table = tmp_path / "sweep.csv"
    sweep.run_sweep([sweep.parse_vary(text) for text in vary], table, duration=4.0, jobs=1,
                    progress=False)
    assert cli.main(["plot", "--sweep", str(table), "--out", str(tmp_path / "pictures")]) == 0
    written = json.loads(capsys.readouterr().out)["written"]
    assert [p.rsplit("/", 1)[-1] for p in written] == ["sweep_map.png"]
    _assert_picture(written[0])


def test_simulate_plot_option_writes_the_run_pictures(tmp_path, capsys):
    assert cli.main(["simulate", "--duration", "4", "--no-progress", "--plot",
                     str(tmp_path)]) == 0
    capsys.readouterr()
    for name in ("time_history.png", "spectra.png", "sifting.png", "frf.png"):
        _assert_picture(tmp_path / name)


def test_blank_picture_fails_the_content_check(tmp_path):
    """The content check itself can fail: a white page does not pass it."""
    blank = tmp_path / "blank.png"
    matplotlib.image.imsave(blank, np.ones((500, 700, 3)))
    with pytest.raises(AssertionError):
        _assert_picture(blank)
