"""Writes host/tests/data/hdd_markers.c3d and its ground truth hdd_markers_truth.csv.

Run once (`pip install c3d numpy`, then `python3 host/tests/data/make_c3d_fixture.py`
from the repository root); both outputs are committed. The C3D file is written by the
`c3d` package from PyPI (0.6.0), not by our code or c3dio's writer, so reading it in
`host/tests/c3d.rs` checks our reader against another implementation of the format.

The marker body (the HDD's rigid marker tree) carries four markers; a fifth
(WRIST) is on the person and not in the layout. The body follows a known
trajectory; each marker position is R(t) p + o(t) in mm with 0.02 mm of seeded
noise, stored as floats at 960 Hz starting at frame 101. Frames with known faults:

- index 7: HDD4 invalid (residual -1): fitted from 3 markers
- index 12: HDD2 and HDD3 invalid: 2 valid markers, skipped
- index 20: HDD1 at NaN with a valid residual: fitted from the other 3
- index 25: only HDD1 valid: skipped

The truth CSV holds t,x,y,z,qw,qx,qy,qz (s, m) of every frame and `expect`
(`pose` or `skip`). `t` is (frame number - 1) / rate, frame 1 at t = 0.
"""

import numpy as np
import c3d

RATE = 960.0
FIRST = 101
FRAMES = 40
LAYOUT = {  # marker-body frame, m (also in host/tests/c3d.rs)
    "HDD1": (0.030, 0.000, 0.000),
    "HDD2": (0.000, 0.040, 0.000),
    "HDD3": (-0.025, -0.020, 0.010),
    "HDD4": (0.000, 0.000, 0.050),
}
LABELS = ["HDD1", "WRIST", "HDD2", "HDD3", "HDD4"]


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def quaternion(r):
    # r is a proper rotation with angle < pi here, so w > 0.
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    return np.array([w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
                     (r[1, 0] - r[0, 1]) / (4 * w)])


def main():
    rng = np.random.default_rng(7)
    writer = c3d.Writer(point_rate=RATE, point_units="mm  ")
    writer.set_start_frame(FIRST)
    truth = ["t,x,y,z,qw,qx,qy,qz,expect"]
    frames = []
    for i in range(FRAMES):
        t = (FIRST - 1 + i) / RATE
        r = rotation([0.3, -0.5, 0.8], 0.4 + 2.0 * t)
        o = np.array([0.45 + 0.1 * t, -0.2 + 0.05 * np.sin(3 * t), 0.9 - 0.2 * t])
        points = np.zeros((len(LABELS), 5))
        for j, name in enumerate(LABELS):
            p = np.array(LAYOUT.get(name, (0.1, 0.1, -0.2)))
            points[j, :3] = (r @ p + o) * 1000.0 + rng.normal(0.0, 0.02, 3)
            points[j, 3] = 0.5  # residual, mm
            points[j, 4] = 3  # cameras bit mask
        invalid = {7: ["HDD4"], 12: ["HDD2", "HDD3"], 25: ["HDD2", "HDD3", "HDD4"]}
        for name in invalid.get(i, []):
            points[LABELS.index(name), 3] = -1.0
        if i == 20:
            points[LABELS.index("HDD1"), :3] = np.nan
        expect = "skip" if i in (12, 25) else "pose"
        q = quaternion(r)
        truth.append(",".join(f"{v:.17g}" for v in [t, *o, *q]) + f",{expect}")
        frames.append((points, np.zeros((0, 0))))
    writer.add_frames(frames)
    writer.set_point_labels(LABELS)
    with open("host/tests/data/hdd_markers.c3d", "wb") as handle:
        writer.write(handle)
    with open("host/tests/data/hdd_markers_truth.csv", "w") as handle:
        handle.write("\n".join(truth) + "\n")


if __name__ == "__main__":
    main()
