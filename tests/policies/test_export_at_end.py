"""``spwrap run ... export=onnx``: each team's last version as ONNX when the run ends (also
a resumed one), the files ``spwrap export RUN`` writes, listed in the summary."""

from __future__ import annotations

import importlib.util
import sys

import pytest
from typer.testing import CliRunner

from spwrap import api
from spwrap.cli.root import app

HAVE_ONNX = all(importlib.util.find_spec(m) for m in ("onnx", "onnxruntime"))
runner = CliRunner()
TINY = ["env=toy", "rounds=1", "steps_per_round=64", "algo.n_epochs=1"]


@pytest.mark.skipif(not HAVE_ONNX, reason="needs the onnx extra: pip install 'spwrap[onnx]'")
def test_a_run_exports_each_teams_last_version_at_its_end_and_at_a_resumes(tmp_path):
    import onnxruntime as ort

    run = tmp_path / "run"
    res = runner.invoke(app, ["run", *TINY, f"run_dir={run}", "export=onnx"])
    assert res.exit_code == 0, res.output
    files = sorted(p.name for p in (run / "export").iterdir())
    assert files == ["predator-p0-v0001.onnx", "prey-p0-v0001.onnx"]
    text = "".join(res.output.split())  # piped output wraps long paths
    for name in files:
        assert f"exported{run.resolve() / 'export' / name}" in text
    before = {n: (run / "export" / n).read_bytes() for n in files}
    by_command = runner.invoke(app, ["export", str(run)])  # the same files, the same bytes
    assert by_command.exit_code == 0, by_command.output
    assert {n: (run / "export" / n).read_bytes() for n in files} == before
    sess = ort.InferenceSession(str(run / "export" / files[1]))
    assert sess.get_inputs()[0].name == "obs"
    summary = api.resume(run, rounds=2)  # export=onnx is the run's: the resumed end exports
    assert summary["export"] == {
        t: str(run.resolve() / "export" / f"{t}-p0-v0002.onnx") for t in ("predator", "prey")
    }
    assert "export" not in api.run([*TINY, f"run_dir={tmp_path / 'plain'}"])
    assert not (tmp_path / "plain" / "export").exists()


def test_export_onnx_without_onnx_is_one_line_before_the_run_starts(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx raises ImportError
    res = runner.invoke(app, ["run", *TINY, f"run_dir={tmp_path / 'run'}", "export=onnx"])
    assert res.exit_code == 1
    assert (
        res.output.strip()
        == "error: export=onnx needs the onnx package: pip install 'spwrap[onnx]'"
    )
    assert not (tmp_path / "run").exists()


def test_export_takes_onnx_or_null():
    res = runner.invoke(app, ["run", "env=toy", "export=tflite"])
    assert res.exit_code == 1 and "bad value for export: 'tflite'" in res.output
