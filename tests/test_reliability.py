"""One rule for every command (issue 19): bad input is refused before any work with one ``error:``
line that says what to do, exit code 1, no traceback, and every old output byte-identical.

The table is ``magic_mirror_dev/bench/reliability.py``'s (``./mm bench reliability`` counts the
same cases per command): real files made once per module (an enrollment, a take, a video, and
broken copies of them), each case one test. Then the all-or-nothing machinery (``atomic.py``) on
real files, and Ctrl-C in a real ``track`` run: exit 130, the old take and report untouched.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from magic_mirror_dev.bench import reliability

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return reliability.make_world(tmp_path_factory.mktemp("reliability"))


@pytest.mark.parametrize("case", reliability.CASES, ids=[f"{c.command}: {c.name}" for c in reliability.CASES])
def test_bad_input_is_refused_cleanly_and_nothing_is_lost(world, case):
    outcome = reliability.run_case(case, world)
    assert outcome.passed, f"{'; '.join(outcome.problems)}\n{outcome.stderr}"


def test_every_command_has_cases():
    commands = {c.command for c in reliability.CASES}
    assert {"landmarks", "enroll", "track", "texture", "caricature", "bake", "export"} <= commands


def test_the_bench_counts_a_failing_case(world):
    """The runner must fail a case whose old output changed or that exits 0 (it is not a stub)."""
    case = reliability.Case("track", "a good CSV read", lambda w: ["track", "--csv", w.out / "rec.csv", "-o",
                                                                   w.out / "take.npz"], "x",
                            lambda w: [w.out / "take.npz"])
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import write_arkit_csv
    from magic_mirror_addon.track.take import load_take

    head = load_head()
    real_argv = case.argv

    def argv(w):
        write_arkit_csv(load_take(w.take), w.out / "rec.csv", head.expression_to_arkit, head.arkit_names)
        return real_argv(w)

    case.argv = argv
    outcome = reliability.run_case(case, world)
    assert not outcome.passed and any("exit code 0" in p for p in outcome.problems)
    assert any("take.npz was changed" in p for p in outcome.problems)


# ---- all-or-nothing writes --------------------------------------------------------------------

def test_outputs_commit_together_and_a_failure_keeps_the_old_files(tmp_path):
    from magic_mirror_addon.atomic import Outputs, leftovers

    a, b = tmp_path / "take.npz", tmp_path / "report.json"
    a.write_bytes(b"old take")
    b.write_bytes(b"old report")
    with pytest.raises(RuntimeError):
        with Outputs() as outs:
            outs.add(a).write_bytes(b"new take")
            outs.add(b)  # never written: the run failed before it
            raise RuntimeError("the run failed half way")
    assert a.read_bytes() == b"old take" and b.read_bytes() == b"old report" and not leftovers(tmp_path)
    with Outputs() as outs:
        outs.add(a).write_bytes(b"new take")
        outs.add(b).write_bytes(b"new report")
        outs.commit()
    assert a.read_bytes() == b"new take" and b.read_bytes() == b"new report" and not leftovers(tmp_path)


def test_a_rename_failing_during_commit_puts_every_old_file_back(tmp_path):
    """The last of three renames fails for real (its temporary lies on another file system, as a
    temp folder elsewhere would): the two files already renamed into place go back to their old bytes."""
    import tempfile

    from magic_mirror_addon.atomic import Outputs, leftovers

    other_fs = Path("/dev/shm")
    if not other_fs.is_dir() or os.stat(other_fs).st_dev == os.stat(tmp_path).st_dev:
        pytest.skip("needs a second file system for a rename that fails")
    names = ("scene.blend", "scene.glb", "scene.abc")
    for n in names:
        (tmp_path / n).write_bytes(b"old " + n.encode())
    with tempfile.TemporaryDirectory(dir=other_fs) as elsewhere:
        with Outputs() as outs:
            outs.add(tmp_path / names[0]).write_bytes(b"new")
            outs.add(tmp_path / names[1]).write_bytes(b"new")
            far = Path(elsewhere) / "scene.abc"
            far.write_bytes(b"new")
            outs.add(tmp_path / names[2], far)
            with pytest.raises(OSError):
                outs.commit()
    for n in names:
        assert (tmp_path / n).read_bytes() == b"old " + n.encode()
    assert not leftovers(tmp_path)


def test_temp_dir_is_removed_on_error(tmp_path):
    from magic_mirror_addon.atomic import temp_dir

    with pytest.raises(KeyboardInterrupt):
        with temp_dir("mm-headless-blender-", tmp_path) as d:
            (d / "x").write_text("x")
            raise KeyboardInterrupt
    assert not list(tmp_path.iterdir())


def test_load_npz_names_every_way_a_file_is_broken(world):
    from magic_mirror_addon.checks import ArgumentError, load_npz

    for kind, path in world.bad_takes.items():
        if kind == "nan":
            continue
        with pytest.raises(ArgumentError, match="take") as info:
            load_npz(path, ("weights", "rotation"), "a take", "run `track`")
        assert "run `track`" in str(info.value)


# ---- Ctrl-C in a real run ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def long_video(tmp_path_factory) -> Path:
    """A real face (the astronaut) held for 1200 frames: long enough to be interrupted mid-run even
    when the test's own process is scheduled late on a busy machine (400 frames could finish first)."""
    import cv2

    from magic_mirror_addon.face import samples

    from media_helpers import write_video

    rgb = cv2.resize(samples.astronaut(), (256, 256))
    return write_video(tmp_path_factory.mktemp("video") / "astronaut.mp4", [rgb] * 1200)


def test_ctrl_c_in_track_exits_130_and_keeps_the_old_take(tmp_path, long_video):
    take, report, csv = tmp_path / "take.npz", tmp_path / "report.json", tmp_path / "take.csv"
    for p in (take, report, csv):
        p.write_bytes(b"old " + p.name.encode())
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "magic_mirror_addon", "track", str(long_video), "-o", str(take),
                             "--csv", str(csv)], cwd=str(ROOT), env=env, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    seen = ""
    deadline = time.monotonic() + 240
    while "tracked 25 frames" not in seen and time.monotonic() < deadline and proc.poll() is None:
        seen += proc.stderr.read(1)
    assert "tracked 25 frames" in seen, seen
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
    rest = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130, seen + rest
    assert "Traceback" not in seen + rest and "cancelled" in rest
    for p in (take, report, csv):
        assert p.read_bytes() == b"old " + p.name.encode(), p
    assert sorted(x.name for x in tmp_path.iterdir()) == ["report.json", "take.csv", "take.npz"]


def test_track_reads_a_csv_into_a_take(tmp_path, world):
    """A good run (a CSV read back into a take) writes its take through the same all-or-nothing path."""
    from magic_mirror_addon.cli import main
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track import write_arkit_csv
    from magic_mirror_addon.track.take import load_take

    head = load_head()
    rec = tmp_path / "rec.csv"
    write_arkit_csv(load_take(world.take), rec, head.expression_to_arkit, head.arkit_names)
    out = tmp_path / "out" / "take.npz"
    assert main(["track", "--csv", str(rec), "-o", str(out)]) == 0
    np.testing.assert_allclose(load_take(out).weights, load_take(world.take).weights, atol=1e-3)


def test_a_run_killed_mid_commit_gets_the_old_file_back(tmp_path):
    """What the bake command does after its Blender died (SIGKILL) between the two renames of a
    commit: the old .blend it had moved aside goes back, the staged new files go."""
    from magic_mirror_addon.headless import _remove_staged

    (tmp_path / ".scene.blend.mm-tmp-old-TOKEN").write_bytes(b"old blend")
    (tmp_path / ".scene.mm-tmp-TOKEN").mkdir()  # the staged .blend and its caches
    (tmp_path / ".scene.mm-tmp-TOKEN" / "scene.blend").write_bytes(b"new")
    (tmp_path / ".scene.mm-tmp-TOKEN.glb").write_bytes(b"new")
    (tmp_path / ".other.mm-tmp-ANOTHER.glb").write_bytes(b"another run's")
    _remove_staged([tmp_path / "scene.blend", tmp_path / "scene.glb"], "TOKEN")
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.mm-tmp-ANOTHER.glb", "scene.blend"]
    assert (tmp_path / "scene.blend").read_bytes() == b"old blend"
