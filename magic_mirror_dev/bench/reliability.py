"""``bench reliability``: bad input, tried on every command as a new user would; how many are refused cleanly.

Each case runs the real command line (``magic_mirror_addon.cli.main``, in this process: the
checks run before any work, so a case takes milliseconds) on real files made here: a small
enrollment and take, and broken copies of them (empty, truncated, not a zip, a video renamed
``.npz``, members missing, NaN weights), out-of-range and non-finite numbers, outputs that cannot
be written (a path under a file, a folder where a file goes) and outputs that collide with inputs.
What a subprocess (headless Blender) prints to the terminal is read as well.

A case passes when all of these hold: exit code 1; exactly one ``error:`` line, holding the
expected words (which say what is wrong); no traceback and no exception escaping ``main``; every
old output that was in place before the run byte-identical after it; no temporary file
(``.mm-tmp-``, ``.part``) or ``.blend1`` left beside the outputs. ``tests/test_reliability.py`` runs the same table, one
test per case. Figures: ``<command>_cases`` tried and ``<command>_passed``, per command, beside the
target (all of them). ``--floor CHECKOUT`` also runs the same cases, in a subprocess, against another
checkout's engine (e.g. ``git worktree add ../before <commit>``: the code before these checks) and
prints its passes beside ours as the floor; a case there gets ``--case-timeout`` seconds (an old
bake that runs Blender on bad input counts as failed when cut off).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import Row

OLD = b"the user's old output: must come out byte-identical\n"


@dataclass
class World:
    """Real input files, good and broken, and places to write, under ``root``."""

    root: Path
    subject: Path = None
    take: Path = None
    photo: Path = None
    video: Path = None
    blocker: Path = None  # a regular file: nothing can be written under it
    out: Path = None  # a folder of old outputs (each holds OLD)
    bad_takes: dict = field(default_factory=dict)
    bad_subjects: dict = field(default_factory=dict)
    not_blend: Path = None


def make_world(root: Path) -> World:
    """The inputs every case uses (about a second: no detection, no fitting, no Blender)."""
    import cv2

    from magic_mirror_addon.face import samples
    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.track.take import Take, save_take

    root = Path(root)
    w = World(root=root)
    head = load_head()
    w.subject = root / "Ada"
    w.subject.mkdir(parents=True)
    enrollment = dict(neutral=head.vertices.astype(np.float32), expression_deltas=head.expression_deltas,
                      expression_names=np.array(head.expression_names), identity=np.zeros(3, np.float32),
                      camera_K=np.array([[[500.0, 0, 128], [0, 500, 128], [0, 0, 1]]]), camera_R=np.eye(3)[None],
                      camera_t=np.array([[0, 0, 0.6]]), image_sizes=np.array([[256, 256]], np.int32),
                      sh=np.zeros((1, 9, 3), np.float32))
    np.savez_compressed(w.subject / "enrollment.npz", **enrollment)
    texture = cv2.resize(samples.astronaut(), (64, 64))
    for name in ("photo_texture.png", "albedo_texture.png", "caricature_texture.png"):
        cv2.imwrite(str(w.subject / name), texture[:, :, ::-1])
    n = 6
    weights = np.zeros((n, len(head.expression_names)), np.float32)  # the jaw opens, a smile comes
    weights[:, head.expression_names.index("jawOpen")] = np.linspace(0.0, 0.8, n)
    weights[:, head.expression_names.index("mouthSmileLeft")] = np.linspace(0.5, 0.0, n)
    take = Take(fps=24.0, time=np.arange(n) / 24.0, rotation=np.repeat(np.eye(3)[None], n, 0),
                translation=np.tile([0.0, 0.0, 0.6], (n, 1)), weights=weights,
                valid=np.ones(n, bool), flagged=np.zeros(n, bool), residual=np.zeros(n),
                landmarks=np.full((n, 468, 2), np.nan, np.float32), K=np.eye(3), image_size=np.array([256, 256]),
                source="made", expression_names=list(head.expression_names))
    w.take = save_take(take, root / "take.npz")
    w.photo = root / "astronaut.png"
    cv2.imwrite(str(w.photo), samples.astronaut()[:, :, ::-1])
    w.video = root / "clip.mp4"
    writer = cv2.VideoWriter(str(w.video), cv2.VideoWriter_fourcc(*"mp4v"), 24.0, (128, 128))
    for k in range(8):
        writer.write(np.full((128, 128, 3), 20 * k, np.uint8))
    writer.release()
    w.blocker = root / "a file"
    w.blocker.write_text("not a folder\n")
    w.out = root / "old outputs"
    w.out.mkdir()
    good = w.take.read_bytes()
    takes = root / "bad takes"
    takes.mkdir()
    (takes / "empty.npz").write_bytes(b"")
    (takes / "truncated.npz").write_bytes(good[: len(good) // 2])
    (takes / "not_a_zip.npz").write_bytes(np.random.default_rng(0).bytes(4000))
    (takes / "video.npz").write_bytes(w.video.read_bytes())
    (takes / "video.mp4").write_bytes(w.video.read_bytes())
    np.savez(takes / "incomplete.npz", fps=np.float64(24.0), time=np.arange(4) / 24.0)  # no weights, no poses
    nan = np.load(w.take)
    np.savez(takes / "nan.npz", **{k: (np.full_like(nan[k], np.nan) if k == "weights" else nan[k]) for k in nan.files})
    w.bad_takes = {p.stem if p.suffix == ".npz" else "mp4": p for p in takes.iterdir()}
    for kind in ("truncated", "incomplete", "empty", "nan", "missing"):
        folder = root / "bad subjects" / kind / "Ada"
        folder.mkdir(parents=True)
        npz = folder / "enrollment.npz"
        good_subject = (w.subject / "enrollment.npz").read_bytes()
        if kind == "truncated":
            npz.write_bytes(good_subject[: len(good_subject) * 2 // 3])
        elif kind == "incomplete":
            np.savez(npz, neutral=enrollment["neutral"])
        elif kind == "empty":
            npz.write_bytes(b"")
        elif kind == "nan":
            np.savez(npz, **{**enrollment, "neutral": np.full_like(enrollment["neutral"], np.nan)})
        for name in ("photo_texture.png", "caricature_texture.png"):
            (folder / name).write_bytes((w.subject / name).read_bytes())
        w.bad_subjects[kind] = folder
    w.not_blend = root / "not really.blend"
    w.not_blend.write_text("this is a text file with a .blend name\n")
    return w


@dataclass
class Case:
    command: str
    name: str
    argv: Callable[[World], list]
    expect: str  # words the one error line must hold (case-insensitive)
    old: Callable[[World], list] = lambda w: []  # outputs in place before the run (hold OLD)


def _o(name: str) -> Callable[[World], Path]:
    return lambda w: w.out / name


def _cases() -> list[Case]:
    c: list[Case] = []
    add = c.append
    # landmarks
    add(Case("landmarks", "json under a file", lambda w: ["landmarks", w.photo, "--json", w.blocker / "lm.json"],
             "cannot write"))
    add(Case("landmarks", "json is a folder", lambda w: ["landmarks", w.photo, "--json", w.out], "is a folder"))
    add(Case("landmarks", "threads 0", lambda w: ["landmarks", w.photo, "--json", w.out / "lm.json", "--threads", "0"],
             "--threads", lambda w: [w.out / "lm.json"]))
    add(Case("landmarks", "json is the input", lambda w: ["landmarks", w.out / "lm.json", "--json", w.out / "lm.json"],
             "also an input", lambda w: [w.out / "lm.json"]))
    # enroll
    for views in ("0", "-3"):
        add(Case("enroll", f"views {views}", lambda w, v=views: ["enroll", w.photo, "--views", v, "-o", w.out / "e"],
                 "--views"))
    for size in ("0", "-1", "100000"):
        add(Case("enroll", f"texture-size {size}",
                 lambda w, s=size: ["enroll", w.photo, "--texture-size", s, "-o", w.out / "e"], "--texture-size"))
    add(Case("enroll", "views not a number", lambda w: ["enroll", w.photo, "--views", "nan", "-o", w.out / "e"],
             "--views"))
    add(Case("enroll", "photo missing", lambda w: ["enroll", w.root / "nobody.jpg", "-o", w.out / "e"], "does not exist"))
    add(Case("enroll", "photo empty", lambda w: ["enroll", w.bad_takes["empty"], "-o", w.out / "e"], "is empty"))
    add(Case("enroll", "nothing to enroll", lambda w: ["enroll", "-o", w.out / "e"], "give one or more photos"))
    add(Case("enroll", "output under a file", lambda w: ["enroll", w.photo, "-o", w.blocker / "anna"], "cannot write"))
    add(Case("enroll", "video missing", lambda w: ["enroll", "--video", w.root / "none.mp4", "-o", w.out / "e"],
             "does not exist"))
    # track
    take_out = _o("take.npz")
    old_take = lambda w: [w.out / "take.npz", w.out / "report.json"]  # noqa: E731
    for flag, value, words in (("--start", "nan", "--start"), ("--start", "-1", "--start"), ("--start", "inf", "--start"),
                               ("--focal", "nan", "--focal"), ("--focal", "0", "--focal"), ("--focal", "-5", "--focal"),
                               ("--end", "nan", "--end"), ("--threads", "0", "--threads")):
        add(Case("track", f"{flag} {value}", lambda w, f=flag, v=value: ["track", w.video, "-o", take_out(w), f, v],
                 words, old_take))
    add(Case("track", "end before start", lambda w: ["track", w.video, "-o", take_out(w), "--start", "2", "--end", "1"],
             "not after", old_take))
    add(Case("track", "fps nan reading a CSV", lambda w: ["track", "--csv", w.photo, "-o", take_out(w), "--fps", "nan"],
             "--fps", old_take))
    add(Case("track", "output under a file", lambda w: ["track", w.video, "-o", w.blocker / "take.npz"], "cannot write"))
    add(Case("track", "csv under a file", lambda w: ["track", w.video, "-o", take_out(w), "--csv", w.blocker / "a.csv"],
             "cannot write", old_take))
    add(Case("track", "csv is the take", lambda w: ["track", w.video, "-o", take_out(w), "--csv", take_out(w)],
             "same file", old_take))
    add(Case("track", "video missing", lambda w: ["track", w.root / "none.mp4", "-o", take_out(w)], "does not exist",
             old_take))
    add(Case("track", "video empty", lambda w: ["track", w.bad_takes["empty"], "-o", take_out(w)], "is empty", old_take))
    add(Case("track", "subject not an enrollment", lambda w: ["track", w.video, "--subject", w.out, "-o", take_out(w)],
             "not an enrollment folder", old_take))
    add(Case("track", "output is the video", lambda w: ["track", w.out / "clip.mp4", "-o", w.out / "clip.mp4"],
             "also an input", lambda w: [w.out / "clip.mp4"]))
    for kind in ("truncated", "incomplete", "empty", "nan"):
        add(Case("track", f"subject {kind}",
                 lambda w, k=kind: ["track", w.video, "--subject", w.bad_subjects[k], "-o", take_out(w)], "enroll",
                 old_take))
    add(Case("track", "csv is a video", lambda w: ["track", "--csv", w.bad_takes["mp4"], "-o", take_out(w)],
             "Live Link Face CSV", old_take))
    add(Case("track", "csv is a picture", lambda w: ["track", "--csv", w.photo, "-o", take_out(w)],
             "Live Link Face CSV", old_take))
    add(Case("track", "nothing to track", lambda w: ["track", "-o", take_out(w)], "give a VIDEO", old_take))
    # texture
    tex = _o("texture.png")
    old_tex = lambda w: [w.out / "texture.png"]  # noqa: E731
    for value in ("nan", "5", "-1", "inf"):
        add(Case("texture", f"strength {value}",
                 lambda w, v=value: ["texture", "--subject", w.subject, "--strength", v, "-o", tex(w)], "--strength",
                 old_tex))
    for kind in ("truncated", "incomplete", "empty", "nan"):
        add(Case("texture", f"subject {kind}", lambda w, k=kind: ["texture", "--subject", w.bad_subjects[k], "-o", tex(w)],
                 "enroll", old_tex))
    add(Case("texture", "subject missing", lambda w: ["texture", "--subject", w.root / "nobody", "-o", tex(w)],
             "not an enrollment folder", old_tex))
    add(Case("texture", "output under a file", lambda w: ["texture", "--subject", w.subject, "-o", w.blocker / "t.png"],
             "cannot write"))
    add(Case("texture", "reference missing",
             lambda w: ["texture", "--subject", w.subject, "--reference", w.root / "none.png", "-o", tex(w)],
             "does not exist", old_tex))
    add(Case("texture", "param nan",
             lambda w: ["texture", "--subject", w.subject, "--param", "levels=nan", "-o", tex(w)], "levels", old_tex))
    # caricature
    cari = _o("cari.npz")
    old_cari = lambda w: [w.out / "cari.npz"]  # noqa: E731
    for flag, value in (("--mu", "nan"), ("--mu", "-1"), ("--mu", "inf"), ("--strength", "nan"), ("--strength", "5"),
                        ("--strength", "-1"), ("--regions", "nose=nan"), ("--regions", "nose=9")):
        add(Case("caricature", f"{flag} {value}",
                 lambda w, f=flag, v=value: ["caricature", "--subject", w.subject, "--take", w.take, f, v, "-o", cari(w)],
                 flag.lstrip("-") if flag != "--regions" else "nose", old_cari))
    for kind in ("empty", "truncated", "not_a_zip", "video", "mp4", "incomplete", "nan"):
        add(Case("caricature", f"take {kind}",
                 lambda w, k=kind: ["caricature", "--subject", w.subject, "--take", w.bad_takes[k], "-o", cari(w)],
                 "take", old_cari))
    for kind in ("truncated", "incomplete", "empty", "nan"):
        add(Case("caricature", f"subject {kind}",
                 lambda w, k=kind: ["caricature", "--subject", w.bad_subjects[k], "--take", w.take, "-o", cari(w)],
                 "enroll", old_cari))
    add(Case("caricature", "output under a file",
             lambda w: ["caricature", "--subject", w.subject, "--take", w.take, "-o", w.blocker / "c.npz"], "cannot write"))
    add(Case("caricature", "output is the take",
             lambda w: ["caricature", "--subject", w.subject, "--take", w.out / "take.npz", "-o", w.out / "take.npz"],
             "also an input", lambda w: [w.out / "take.npz"]))
    # bake
    blend = _o("scene.blend")
    old_blend = lambda w: [w.out / "scene.blend", w.out / "scene.glb", w.out / "scene.abc"]  # noqa: E731

    def bake(w, *extra, subject=None, take=None):
        return ["bake", "--subject", subject or w.subject, "--take", take or w.take, "-o", blend(w), *extra]

    for value in ("nan", "-1", "5", "inf"):
        add(Case("bake", f"strength {value}", lambda w, v=value: bake(w, "--strength", v), "--strength", old_blend))
    for kind in ("empty", "truncated", "not_a_zip", "video", "mp4", "incomplete", "nan"):
        add(Case("bake", f"take {kind}", lambda w, k=kind: bake(w, take=w.bad_takes[k]), "take", old_blend))
    for kind in ("truncated", "incomplete", "empty", "nan", "missing"):
        add(Case("bake", f"subject {kind}", lambda w, k=kind: bake(w, subject=w.bad_subjects[k]), "enroll", old_blend))
    add(Case("bake", "output under a file",
             lambda w: ["bake", "--subject", w.subject, "--take", w.take, "-o", w.blocker / "s.blend"], "cannot write"))
    add(Case("bake", "output not .blend",
             lambda w: ["bake", "--subject", w.subject, "--take", w.take, "-o", w.out / "scene.txt"], ".blend"))
    for flag in ("--gltf", "--abc", "--render"):
        suffix = {"--gltf": ".glb", "--abc": ".abc", "--render": ".mp4"}[flag]
        add(Case("bake", f"{flag} under a file", lambda w, f=flag, s=suffix: bake(w, f, w.blocker / f"x{s}"),
                 "cannot write", old_blend))
    add(Case("bake", "abc is the .blend", lambda w: bake(w, "--abc", w.out / "scene.blend"), ".abc", old_blend))
    add(Case("bake", "gltf and render the same", lambda w: bake(w, "--gltf", w.out / "x.glb", "--render", w.out / "x.glb"),
             "same file", old_blend))
    add(Case("bake", "package not empty", lambda w: bake(w, "--package", w.out), "not empty", old_blend))
    add(Case("bake", "package under a file", lambda w: bake(w, "--package", w.blocker / "pkg"), "cannot write", old_blend))
    # export
    old_exports = lambda w: [w.out / "scene.glb", w.out / "scene.abc", w.out / "scene.csv"]  # noqa: E731
    add(Case("export", "not a .blend", lambda w: ["export", w.not_blend, "--gltf", w.out / "scene.glb"],
             "not a .blend", old_exports))
    add(Case("export", "a take as the .blend", lambda w: ["export", w.take, "--gltf", w.out / "scene.glb"],
             "not a .blend", old_exports))
    add(Case("export", "empty .blend", lambda w: ["export", w.bad_takes["empty"], "--gltf", w.out / "scene.glb"],
             "is empty", old_exports))
    add(Case("export", "missing .blend", lambda w: ["export", w.root / "none.blend", "--gltf", w.out / "scene.glb"],
             "does not exist", old_exports))
    for flag, name in (("--gltf", "x.glb"), ("--abc", "x.abc"), ("--csv", "x.csv")):
        add(Case("export", f"{flag} under a file",
                 lambda w, f=flag, n=name: ["export", w.out / "scene.blend", f, w.blocker / n], "cannot write",
                 lambda w: [w.out / "scene.blend", *old_exports(w)]))
    add(Case("export", "nothing to export", lambda w: ["export", w.out / "scene.blend"], "nothing to export",
             lambda w: [w.out / "scene.blend"]))
    add(Case("export", "gltf not .glb", lambda w: ["export", w.out / "scene.blend", "--gltf", w.out / "scene.txt"],
             ".glb", lambda w: [w.out / "scene.blend"]))
    if Path("/proc/self").is_dir():  # a file system that refuses every new file, even to root
        ro = Path("/proc")
        add(Case("landmarks", "json on a read-only file system", lambda w: ["landmarks", w.photo, "--json",
                                                                          ro / "lm.json"], "cannot write"))
        add(Case("enroll", "output on a read-only file system", lambda w: ["enroll", w.photo, "-o", ro / "anna"],
                 "cannot write"))
        add(Case("track", "output on a read-only file system", lambda w: ["track", w.video, "-o", ro / "t.npz"],
                 "cannot write"))
        add(Case("texture", "output on a read-only file system",
                 lambda w: ["texture", "--subject", w.subject, "-o", ro / "t.png"], "cannot write"))
        add(Case("caricature", "output on a read-only file system",
                 lambda w: ["caricature", "--subject", w.subject, "--take", w.take, "-o", ro / "c.npz"], "cannot write"))
        add(Case("bake", "output on a read-only file system",
                 lambda w: ["bake", "--subject", w.subject, "--take", w.take, "-o", ro / "s.blend"], "cannot write"))
        add(Case("export", "gltf on a read-only file system",
                 lambda w: ["export", w.out / "scene.blend", "--gltf", ro / "x.glb"], "cannot write",
                 lambda w: [w.out / "scene.blend"]))
    return c


CASES = _cases()


@dataclass
class Outcome:
    passed: bool
    problems: list[str]
    rc: int | None
    stderr: str


def run_case(case: Case, world: World) -> Outcome:
    """Run ``case`` through ``cli.main`` and check the one rule (see the module docstring)."""
    from magic_mirror_addon.cli import main

    for stale in world.out.iterdir():  # every case starts from the same old outputs
        if stale.is_dir():
            import shutil

            shutil.rmtree(stale)
        else:
            stale.unlink()
    old = [Path(p) for p in case.old(world)]
    for p in old:
        p.write_bytes(b"BLENDER-v500 " + OLD if p.suffix == ".blend" else OLD)
    before = {p: p.read_bytes() for p in old}
    argv = [str(a) for a in case.argv(world)]
    err, out = io.StringIO(), io.StringIO()
    problems: list[str] = []
    rc = None
    with tempfile.TemporaryFile() as child_err:  # what subprocesses (headless Blender) print reaches the user too
        saved = os.dup(2)
        os.dup2(child_err.fileno(), 2)
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                try:
                    rc = main(argv)
                except SystemExit as exc:  # argparse
                    rc = exc.code if isinstance(exc.code, int) else 1
                except BaseException:  # noqa: BLE001 - a traceback reaching the user is what this bench counts
                    problems.append("an exception escaped: " + traceback.format_exc().splitlines()[-1])
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        child_err.seek(0)
        text = err.getvalue() + child_err.read().decode("utf-8", "replace")
    if rc != 1:
        problems.append(f"exit code {rc}, not 1")
    if "Traceback" in text:
        problems.append("a traceback was printed")
    lines = [ln for ln in text.splitlines() if ln.startswith("error:")]
    if len(lines) != 1:
        problems.append(f"{len(lines)} error: lines")
    elif case.expect.lower() not in lines[0].lower():
        problems.append(f"the error line lacks {case.expect!r}: {lines[0]}")
    for p, data in before.items():
        if not p.exists() or p.read_bytes() != data:
            problems.append(f"{p.name} was changed or removed")
    left = [p.name for p in world.out.iterdir()
            if ".mm-tmp-" in p.name or p.name.endswith((".part", ".tmp.npz", ".blend1"))]
    if left:
        problems.append(f"temporaries left: {left}")
    return Outcome(not problems, problems, rc, text)


def add_arguments(parser) -> None:
    parser.add_argument("--only-command", help="run the cases of one command only")
    parser.add_argument("--floor", type=Path, help="another checkout whose engine runs the same cases (the floor)")
    parser.add_argument("--case-timeout", type=float, default=60.0, help="seconds per case in the --floor run")


def run_all(only: str | None = None, timeout: float | None = None) -> list[tuple[Case, Outcome]]:
    """Every case (of ``only``) on a fresh world; ``timeout``: seconds per case (SIGALRM) or none."""

    def alarm(*_):
        raise TimeoutError(f"took over {timeout:g} s")

    with tempfile.TemporaryDirectory(prefix="mm-reliability-") as tmp:
        world = make_world(Path(tmp))
        results = []
        for case in CASES:
            if only not in (None, case.command):
                continue
            if timeout:
                signal.signal(signal.SIGALRM, alarm)
                signal.alarm(int(timeout))
            try:
                outcome = run_case(case, world)
            except TimeoutError as exc:
                outcome = Outcome(False, [str(exc)], None, "")
            finally:
                if timeout:
                    signal.alarm(0)
            results.append((case, outcome))
    return results


def _floor(checkout: Path, only: str | None, timeout: float) -> dict[str, list[int]]:
    """{command: [passes, passes when the wording of the error line is not judged]} of the same
    cases against ``checkout``'s engine (in a subprocess)."""
    script = f"""
import importlib.util, json, sys
sys.path.insert(0, {str(checkout.resolve())!r})
import magic_mirror_addon, magic_mirror_dev.bench
spec = importlib.util.spec_from_file_location("magic_mirror_dev.bench.reliability", {__file__!r})
mod = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = mod
spec.loader.exec_module(mod)
res = mod.run_all({only!r}, {timeout!r})
out = {{}}
for case, o in res:
    strict, loose = out.setdefault(case.command, [0, 0])
    out[case.command] = [strict + int(o.passed),
                         loose + int(all(p.startswith("the error line lacks") for p in o.problems))]
print("FLOOR " + json.dumps(out))
"""
    proc = subprocess.run([sys.executable, "-c", script], cwd=str(checkout), capture_output=True, text=True)
    line = next((ln for ln in proc.stdout.splitlines()[::-1] if ln.startswith("FLOOR ")), None)
    if line is None:
        print(f"the --floor run failed (exit {proc.returncode}): {proc.stderr[-2000:]}", file=sys.stderr)
        return {}
    return json.loads(line[6:])


def run(args) -> list[Row]:
    only = getattr(args, "only_command", None)
    results = run_all(only)
    floor = _floor(args.floor, only, args.case_timeout) if getattr(args, "floor", None) else {}
    rows = []
    commands = list(dict.fromkeys(case.command for case, _ in results))
    for command in commands:
        mine = [o for case, o in results if case.command == command]
        rows.append(Row(f"{command}_cases", len(mine), "cases", "bad inputs tried"))
        ref = (f"floor (before, same cases): {floor[command][0]} ({floor[command][1]} not judging the wording); "
               if command in floor else "")
        rows.append(Row(f"{command}_passed", sum(o.passed for o in mine), "cases",
                        f"{ref}target: all {len(mine)} refused cleanly, nothing lost"))
    total = sum(o.passed for _, o in results)
    rows.append(Row("all_cases", len(results), "cases", ""))
    strict, loose = (sum(v[0] for v in floor.values()), sum(v[1] for v in floor.values())) if floor else (0, 0)
    ref = f"floor (before, same cases): {strict} ({loose} not judging the wording); " if floor else ""
    rows.append(Row("all_passed", total, "cases", f"{ref}target {len(results)}"))
    if floor:
        rows.append(Row("floor_all_passed", strict, "cases", f"the --floor checkout {args.floor.name}"))
        rows.append(Row("floor_all_clean", loose, "cases", "the same, not judging the wording of the error line"))
    for case, o in results:
        if not o.passed:
            print(f"FAILED {case.command}: {case.name}: {'; '.join(o.problems)}")
    return rows
