from __future__ import annotations

import re
import shutil
import subprocess
import tempfile

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from spwrap import api
from spwrap.cli.root import app
from spwrap.errors import SpwrapError
from spwrap.evaluation import plots
from spwrap.evaluation.play import save_gif
from spwrap.storage.store import RunStore

TINY = ["env=toy", "rounds=3", "steps_per_round=64", "algo.n_epochs=1"]
PNG = b"\x89PNG\r\n\x1a\n"
runner = CliRunner()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("reportruns")
    dirs = []
    for seed in (0, 1):
        d = base / f"s{seed}"
        api.run([*TINY, f"seed={seed}", f"run_dir={d}"])
        dirs.append(d)
    return dirs


def is_png(path):
    return path is not None and path.exists() and path.read_bytes()[:8] == PNG


def test_plots_from_a_real_run(runs, tmp_path):
    curves = plots.training_curves(runs, tmp_path / "curves.png", ["uniform", "uniform"])
    assert is_png(curves)
    x, mean, std = plots.curve_stats([plots.read_metrics(d) for d in runs], "prey", "win_rate")
    assert x.tolist() == [0, 1, 2] and np.all(std >= 0)
    single = [plots.read_metrics(runs[0])]
    _, m1, s1 = plots.curve_stats(single, "prey", "win_rate")
    assert np.all(s1 == 0)
    store = RunStore(runs[0] / "run.db")
    try:
        freq = plots.sampling_frequencies(store)
        assert set(freq) == {("predator", "prey"), ("prey", "predator")}
        mat, vids, rounds = freq[("prey", "predator")]
        assert rounds == [0, 1, 2] and vids[0] == "predator-p0-v0000"
        np.testing.assert_allclose(mat.sum(axis=0), 1.0)  # shares per round
        # round 0 of the prey: the predator has v0000 and v0001 to pick from, no later one
        assert set(vids) >= {"predator-p0-v0000", "predator-p0-v0001"}
        paths = plots.sampling_heatmaps(store, tmp_path)
        assert len(paths) == 2 and all(is_png(p) for p in paths)
    finally:
        store.close()
    assert plots.training_curves([tmp_path], tmp_path / "none.png") is None


def test_trajectory_plot_2d_3d_and_skips_non_positions(tmp_path):
    teams = {"predator": ["predator_0"], "prey": ["prey_0"]}
    t = np.linspace(0, 1, 20)[:, None]
    traj2 = {"predator_0": np.hstack([t, t, t]), "prey_0": np.hstack([1 - t, t, t])}
    assert is_png(plots.trajectory_plot(traj2, teams, tmp_path / "t2.png"))
    assert is_png(plots.trajectory_plot(traj2, teams, tmp_path / "t3.png", dims=3))
    assert plots.trajectory_plot({"predator_0": np.zeros(5)}, teams, tmp_path / "x.png") is None
    assert plots.trajectory_plot({}, teams, tmp_path / "y.png") is None
    assert not (tmp_path / "x.png").exists()


def test_play_writes_a_gif_of_the_whole_episode(runs, tmp_path):
    gif = tmp_path / "ep.gif"
    rec = api.play(runs[0], {"prey": 0, "predator": "latest"}, gif=gif)
    assert rec.players["prey"].version == "prey-p0-v0000"
    assert rec.players["predator"].version == "predator-p0-v0003"
    assert len(rec.frames) == rec.length + 1  # the start and every step
    with Image.open(gif) as img:
        assert img.n_frames >= 2 and img.size[0] >= 240
    res = runner.invoke(
        app, ["play", str(runs[0]), "--gif", str(tmp_path / "b.gif"), "-v", "predator=0"]
    )
    assert res.exit_code == 0, res.output
    assert "predator=predator-p0-v0000" in res.stdout and "gif:" in res.stdout
    for args, fragment in (
        (["-v", "wolf=1"], "unknown team 'wolf'"),
        (["-v", "prey"], "TEAM=VERSION"),
        (["-v", "prey=v9"], "unknown version 'v9'"),
        (["--trajectory", str(tmp_path / "t.png")], "no trajectory"),
    ):
        res = runner.invoke(app, ["play", str(runs[0]), *args])
        assert res.exit_code == 1 and fragment in res.output, (args, res.output)
    with pytest.raises(SpwrapError):
        save_gif([], tmp_path / "none.gif")


def test_play_keeps_every_nth_frame_and_reports_progress(runs, tmp_path):
    seen: list[tuple[str, int, int | None]] = []
    rec = api.play(
        runs[0],
        gif=tmp_path / "s.gif",
        frame_stride=3,
        progress=lambda stage, done, total: seen.append((stage, done, total)),
    )
    kept = [i for i in range(rec.length + 1) if i % 3 == 0 or i == rec.length]
    assert len(rec.frames) == len(kept)
    with Image.open(tmp_path / "s.gif") as img:
        assert img.n_frames == len(kept)
    played = [d for st, d, _ in seen if st == "playing"]
    written = [(d, t) for st, d, t in seen if st == "writing GIF"]
    assert played == list(range(1, rec.length + 1))
    assert written == [(i, len(kept)) for i in range(1, len(kept) + 1)]
    gif = tmp_path / "c.gif"
    res = runner.invoke(app, ["play", str(runs[0]), "--gif", str(gif), "--every", "3"])
    assert res.exit_code == 0, res.output
    assert f"({len(kept)} frames)" in res.stdout
    res = runner.invoke(app, ["play", str(runs[0]), "--gif", str(gif), "--every", "0"])
    assert res.exit_code == 1 and "error: --every 0" in res.output
    help_text = " ".join(runner.invoke(app, ["play", "--help"]).output.split())
    assert "--every" in help_text and "N-th frame" in help_text


def test_report_of_one_run_is_self_contained(runs):
    res = api.report([runs[0]], ["every=2", "episodes=2"])
    html = res.html.read_text()
    imgs = re.findall(r"<img [^>]*src='([^']*)'", html)
    assert len(imgs) >= 6 and all(s.startswith("data:image/png;base64,") for s in imgs)
    assert not re.search(r"(src|href)=['\"]?(https?:|file:|/)", html)  # nothing external
    for title in (
        "Config",
        "Training curves",
        "Master tournament",
        "Ratings",
        "Opponent sampling",
        "An episode",
    ):
        assert f"<h2>{title}" in html
    md = res.markdown.read_text()
    links = re.findall(r"!\[[^]]*\]\(([^)]+)\)", md)
    assert len(links) == len(imgs)
    assert all((res.markdown.parent / link).exists() for link in links)
    assert "progress score" in md and "| version | Elo |" in md
    assert (runs[0] / "evaluation" / "ratings.json").exists()
    assert res.played > 0
    again = api.report([runs[0]], ["every=2", "episodes=2"])
    assert again.played == 0  # every match came from the cache


def test_report_of_several_runs_has_the_crosstest(runs, tmp_path):
    res = runner.invoke(
        app, ["report", "-q", *map(str, runs), "episodes=1", "search_radius=2", f"out={tmp_path}"]
    )
    assert res.exit_code == 0, res.output
    html = (tmp_path / "report.html").read_text()
    assert "<h2>Crosstest</h2>" in html and "<h2>Training curves of all runs</h2>" in html
    assert "Samplers over seeds" in html  # both runs use the uniform sampler
    assert is_png(tmp_path / "figures" / "curves_all.png")
    md = (tmp_path / "report.md").read_text()
    assert "## Crosstest" in md and "| # | run | sampler | score |" in md
    res = runner.invoke(app, ["report", str(runs[0]), "bogus=1"])
    assert res.exit_code == 1 and "unknown option 'bogus'" in res.output


MARK = """<script>
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++;
  }
  document.body.setAttribute('data-figures', ok + '/' + imgs.length);
});
</script>"""


def chromium(*args):
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [
                exe,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                f"--user-data-dir={profile}",
                "--virtual-time-budget=10000",
                *args,
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )


@pytest.mark.skipif(
    not (shutil.which("chromium") or shutil.which("chromium-browser")),
    reason="headless Chromium is not installed (apt-get install chromium)",
)
def test_report_opens_in_headless_chromium_with_every_figure(runs, tmp_path):
    res = api.report([runs[1]], ["every=2", "episodes=1", f"out={tmp_path}"])
    html = res.html.read_text()
    n_imgs = html.count("<img ")
    page = tmp_path / "checked.html"
    page.write_text(html.replace("</body>", MARK + "</body>"))
    shot = tmp_path / "shot.png"
    out = chromium(f"--screenshot={shot}", "--window-size=1200,3000", page.as_uri())
    assert shot.exists(), out.stderr[-2000:]
    with Image.open(shot) as img:
        assert img.size == (1200, 3000)
        colors = img.convert("L").getextrema()
        assert colors[0] < 100 < colors[1]  # not a blank page
    dom = chromium("--dump-dom", page.as_uri())
    found = re.search(r'data-figures="(\d+)/(\d+)"', dom.stdout)
    assert found, dom.stderr[-2000:]
    assert int(found.group(2)) == n_imgs >= 6
    assert found.group(1) == found.group(2), "some figures did not load"


def test_tables_and_captions_say_what_they_show(runs):
    res = runner.invoke(app, ["tournament", str(runs[0]), "episodes=1", "-q"])
    assert res.exit_code == 0, res.output
    assert "predator win rate, a draw counted as half a win" in res.stdout
    md = api.report([runs[0]], ["every=2", "episodes=1"]).markdown.read_text()
    # the trainer's metrics.csv has four curves: the caption names the four panels
    assert "![win rate, mean reward, mean episode length, online Elo per round and team]" in md
    assert "a draw counted as half a win; rows prey's versions in training order, top-down" in md
