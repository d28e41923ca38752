"""Build-time worker of tools/rebuild_styles.py, run in a separate interpreter whose path holds
onnx and onnxruntime (never the project's environment, never Blender): bakes one style of the
multistyle26 network into the graph (its style_weights input becomes a one-hot initializer),
constant-folds it with onnxruntime, and saves the reference outputs used to verify the result.

usage: style_convert_worker.py MODEL.onnx OUT_DIR STYLE [STYLE...] --probe PROBE.npy
"""

import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import numpy_helper


def bake(model_path: str, style: int, n_styles: int, out: Path) -> None:
    m = onnx.load(model_path)
    w = np.zeros(n_styles, np.float32)
    w[style] = 1.0
    name = "style_weights"
    m.graph.initializer.append(numpy_helper.from_array(w, name))
    keep = [i for i in m.graph.input if i.name != name]
    del m.graph.input[:]
    m.graph.input.extend(keep)
    tmp = out.with_suffix(".baked.onnx")
    onnx.save(m, str(tmp))
    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_BASIC
    so.optimized_model_filepath = str(out)
    ort.InferenceSession(str(tmp), so, providers=["CPUExecutionProvider"])
    tmp.unlink()


def main(argv):
    model, out_dir = argv[0], Path(argv[1])
    probe_i = argv.index("--probe")
    styles = [int(s) for s in argv[2:probe_i]]
    probe = np.load(argv[probe_i + 1])  # (1, 3, H, W) float32 in [0, 1]
    sess = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    n_styles = [i for i in sess.get_inputs() if i.name == "style_weights"][0].shape[0]
    for s in styles:
        w = np.zeros(n_styles, np.float32)
        w[s] = 1.0
        ref = sess.run(None, {"image": probe, "style_weights": w})[0]
        np.save(out_dir / f"reference_{s:02d}.npy", ref)
        bake(model, s, n_styles, out_dir / f"style_{s:02d}.onnx")
        print(f"style {s}: baked", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
