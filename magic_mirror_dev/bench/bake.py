"""``bench bake``: footage in, caricature vertices out, and the Blender bake, on two clips:
``../shared/media/lp_d6.mp4`` (development footage, 1,008 frames, read only; the template head as
the subject, so no enrollment is needed) and the demo's footage (``out/demo/footage.mp4`` with its
astronaut enrollment; run ``./mm demo`` first, or ``--demo DIR``).

Per clip: ``track_fps`` (decode -> landmarks -> pose and 46 weights), ``end_to_end_fps`` (decode ->
track -> regular mesh -> translator with latent smoothing -> caricature vertices posed as tracked,
streamed in chunks, tracking the next chunk in a second thread while this one is translated; the camera's focal length from a first untimed pass, given to both timed passes),
``peak_memory_mb`` (peak resident memory of this process while streaming the whole clip, sampled
every 10 ms, its resident memory before beside it: equal peaks on 1,008 and 72 frames = bounded), ``rig_vs_exact_mm`` (mean distance between the
caricature rig alone and the exact per-frame translator result), and, in headless Blender (the
add-on's operators), ``blender_write_ms_per_frame`` (making the caricature object, its 47 shape
keys, keyframes, corrective modifier, material and eyes, per frame of the take) beside the bake's
engine part. Keys without a suffix are lp_d6's; ``*_demo`` the demo footage's.
"""

from __future__ import annotations

import json
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from magic_mirror_addon.paths import ROOT_DIR

from . import Row

MEDIA = ROOT_DIR.parent / "shared" / "media"
if not MEDIA.is_dir():
    MEDIA = ROOT_DIR.parents[1] / "shared" / "media"
TARGET_FPS = 25.0


def add_arguments(parser) -> None:
    parser.add_argument("--demo", type=Path, default=ROOT_DIR / "out" / "demo", help="the demo's output folder")
    parser.add_argument("--no-blender", action="store_true", help="skip the headless Blender bake")


def _current_rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


class PeakRSS:
    """The peak resident memory of this process while the ``with`` block runs (sampled every 10 ms)."""

    def __enter__(self) -> "PeakRSS":
        self.peak = _current_rss_mb()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(0.01):
            self.peak = max(self.peak, _current_rss_mb())

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _current_rss_mb())


def template_subject(folder: Path) -> Path:
    """An enrollment folder of the template head itself (the subject of the lp_d6 run)."""
    from PIL import Image

    from magic_mirror_addon.camera import orbit_camera
    from magic_mirror_addon.head import load_head

    head = load_head()
    folder.mkdir(parents=True, exist_ok=True)
    cam = orbit_camera(0.0, 0.0, 0.6, head.vertices.mean(0), 800.0, 512, 512)
    np.savez_compressed(folder / "enrollment.npz", neutral=head.vertices.astype(np.float32),
                        expression_deltas=head.expression_deltas.astype(np.float32),
                        expression_names=np.array(head.expression_names),
                        identity=np.zeros(len(head.identity_sigma), np.float32), camera_K=cam.K[None],
                        camera_R=cam.R[None], camera_t=cam.t[None], image_sizes=np.array([[512, 512]], np.int32),
                        sh=np.zeros((1, 9, 3), np.float32))
    Image.fromarray(np.full((256, 256, 3), 190, np.uint8)).save(folder / "photo_texture.png")
    return folder


def measure_clip(clip: Path, subject: Path, log, out_dir: Path) -> dict:
    """Track alone, then the whole stream to posed caricature vertices; the take is saved for Blender."""
    from magic_mirror_addon.bake import rig
    from magic_mirror_addon.bake.pipeline import bake_take
    from magic_mirror_addon.track import TrackInfo, subject_model, take_from_frames, track_video
    from magic_mirror_addon.enroll import load_enrollment
    from magic_mirror_addon.track.take import save_take
    from magic_mirror_addon.translate import load_translator

    model = subject_model(subject)
    e = load_enrollment(subject)
    load_translator()  # loaded (and cached) before the memory is measured, as bake_take finds it

    log(f"{clip.name}: the take (and the camera's focal length, estimated from the first frames)")
    info = TrackInfo()
    results = list(track_video(clip, model, info=info))
    take = take_from_frames(results, info.fps, info.K, info.image_size, source=str(clip),
                            expression_names=model.expression_names)
    take_path = save_take(take, out_dir / f"{clip.stem}.npz")
    del results
    log(f"{clip.name}: track alone, timed")
    t0, c0 = time.perf_counter(), time.process_time()
    n = sum(1 for _ in track_video(clip, model, info=TrackInfo(), K=info.K))
    track_s, track_cpu = time.perf_counter() - t0, time.process_time() - c0

    log(f"{clip.name}: end to end ({n} frames)")
    rss_before = _current_rss_mb()
    poses: list = []

    def weight_chunks():
        buf = []
        for r in track_video(clip, model, info=TrackInfo(), K=info.K):
            buf.append(r)
            if len(buf) == rig.CHUNK:
                yield _chunk(buf, poses)
                buf = []
        if buf:
            yield _chunk(buf, poses)

    def pose(w, exact):
        R, t = poses.pop(0)
        rig.pose_in_camera(exact, R, t)  # what a renderer or a live preview would draw

    # the engine's bake (the Bake operator's, without the corrective file), fed straight from the
    # tracker: tracking the next chunk in a second thread while this one is translated
    with PeakRSS() as memory:
        baked = bake_take(e, rig.prefetch(weight_chunks()), on_frames=pose)
    frames = baked.stats.frames
    e2e_s, e2e_cpu = baked.timings["frames_s"], baked.timings["frames_cpu_s"]
    return {"frames": frames, "track_fps": n / track_s, "end_to_end_fps": frames / e2e_s,
            "track_fps_cpu": n / track_cpu, "end_to_end_fps_cpu": frames / e2e_cpu,
            "peak_memory_mb": memory.peak, "rss_before_mb": rss_before,
            "rig_vs_exact_mm": baked.stats.rig_vs_exact_mm, "take": take_path,
            "size": tuple(int(x) for x in info.image_size)}


def _chunk(results: list, poses: list) -> np.ndarray:
    """Weights (n, 46) of tracked frames; their poses queued for the posing step."""
    poses.append((np.stack([r.rotation for r in results]), np.stack([r.translation for r in results])))
    return np.stack([r.weights for r in results]).astype(np.float32)


def blender_bake(subject: Path, take: Path, out_dir: Path) -> dict:
    """The headless bake (operators/headless.py) of ``take``: its timings."""
    blend = out_dir / f"{take.stem}.blend"
    proc = subprocess.run([sys.executable, str(ROOT_DIR / "operators" / "headless.py"), "bake", str(subject),
                           str(take), str(blend), "--name", "Bench"], capture_output=True, text=True)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    made = json.loads(line[-1]) if line else {"error": proc.stderr[-2000:]}
    if proc.returncode != 0 or "error" in made:
        raise RuntimeError(f"headless bake failed: {made.get('error')}")
    return made


def run(args) -> list[Row]:
    def log(msg):
        print(f"[bench bake] {msg}", file=sys.stderr, flush=True)

    rows: list[Row] = []
    tmp = Path(tempfile.mkdtemp(prefix="mm-bench-bake-"))
    try:
        runs = []
        lp = MEDIA / "lp_d6.mp4"
        if lp.is_file():
            runs.append(("", lp, template_subject(tmp / "template")))
        else:
            rows.append(Row("end_to_end_fps", None, "", f"not measured: {lp} is missing"))
        demo = Path(args.demo)
        if (demo / "footage.mp4").is_file() and (demo / "astronaut" / "enrollment.npz").is_file():
            runs.append(("_demo", demo / "footage.mp4", demo / "astronaut"))
        else:
            rows.append(Row("end_to_end_fps_demo", None, "", f"not measured: run ./mm demo first ({demo})"))
        for suffix, clip, subject in runs:
            m = measure_clip(clip, subject, log, tmp)
            where = f"{clip.name} {m['size'][0]}x{m['size'][1]}, {m['frames']} frames"
            rows += [
                Row(f"end_to_end_fps{suffix}", m["end_to_end_fps"], "fps",
                    f"target >= {TARGET_FPS:g}; track alone {m['track_fps']:.1f} fps; {where}"),
                Row(f"track_fps{suffix}", m["track_fps"], "fps", "decode + landmarks + pose and weights"),
                Row(f"end_to_end_fps_cpu{suffix}", m["end_to_end_fps_cpu"], "fps",
                    f"frames per second of this process's CPU time (what idle cores give, both threads "
                    f"summed); track alone {m['track_fps_cpu']:.1f}"),
                Row(f"peak_memory_mb{suffix}", m["peak_memory_mb"], "MB",
                    f"peak resident while streaming the clip; {m['rss_before_mb']:.0f} MB before"),
                Row(f"rig_vs_exact_mm{suffix}", m["rig_vs_exact_mm"], "mm",
                    "rig alone vs exact translator result, mean over frames and vertices"),
            ]
            if not args.no_blender:
                log(f"{clip.name}: headless Blender bake")
                made = blender_bake(subject, m["take"], tmp)
                frames = max(1, made.get("frames", 1))
                rows.append(Row(f"blender_write_ms_per_frame{suffix}", made["blender_s"] * 1000 / frames, "ms",
                                f"object, keys, corrective, material, eyes; engine part "
                                f"{made['engine_s'] * 1000 / frames:.1f} ms/frame; {frames} frames"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return rows
