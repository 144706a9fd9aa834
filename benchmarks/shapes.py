"""Built-in body generation and shape-file reading times.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/shapes.py [--repeat 3]

Prints

* ``bodies.itokawa_like`` mesh generation (uncached) per subdivision level, and a cached call;
* reading the full Gaskell Itokawa Q=64 model (49,152 facets) as OBJ through trimesh, and the same
  mesh written as a PDS ``v/f`` .tab, a numbered plate file and a Gaskell ICQ grid (Q=64, rebuilt
  from the SBMT export, which keeps the ICQ vertex order); ``ratio`` is the time over trimesh's OBJ.

Timings are the best of ``--repeat`` runs (the machine is shared; the load average is printed).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from hopopt import bodies  # noqa: E402
from hopopt.data import data_dir  # noqa: E402
from hopopt.io.shapes import read_shape, write_shape  # noqa: E402


def best(fn, repeat):
    t = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t = min(t, time.perf_counter() - t0)
    return t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}")

    print("\nitokawa_like generation (uncached)")
    print(f"{'subdiv':>6} {'facets':>7} {'time [s]':>9}")
    for sub in (3, 4, 5):
        def gen(sub=sub):
            bodies._itokawa_like_mesh.cache_clear()
            return bodies.itokawa_like(sub)
        t = best(gen, args.repeat)
        print(f"{sub:>6} {20 * 4**sub:>7} {t:>9.3f}")
    bodies.itokawa_like()
    print(f"cached call: {best(bodies.itokawa_like, args.repeat) * 1e3:.2f} ms (Body construction + validation)")

    src = data_dir() / "itokawa" / "itokawa_gaskell64q_m.obj"
    raw = data_dir() / "itokawa" / "original_itokawa_low_km.obj"
    if not (src.exists() and raw.exists()):
        print(f"\n{src} or {raw} absent: skipping the reader timings")
        return
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        v, f = read_shape(src)
        files = {"OBJ (trimesh)": src,
                 "PDS v/f .tab": write_shape(tmp / "vf.tab", v, f, fmt="tab"),
                 "numbered plate": write_shape(tmp / "plate.tab", v, f, fmt="plate")}
        rows = [line[2:].strip() for line in raw.read_text().splitlines() if line.startswith("v ")]
        icq = tmp / "q64.icq"
        icq.write_text("64\n" + "\n".join(rows) + "\n")
        files["Gaskell ICQ Q=64"] = icq
        print(f"\nreading the Gaskell Itokawa Q=64 model ({len(f)} facets)")
        print(f"{'format':<18} {'MB':>6} {'time [s]':>9} {'ratio':>6}")
        ref = None
        for name, path in files.items():
            t = best(lambda path=path: read_shape(path), args.repeat)
            ref = ref or t
            print(f"{name:<18} {path.stat().st_size / 1e6:>6.2f} {t:>9.3f} {t / ref:>6.2f}")


if __name__ == "__main__":
    main()
