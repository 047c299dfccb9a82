"""DIS optical flow on every image shape the masks' boxes can take: no crash, the right flow."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from rgs_edge.perception.dis_flow import dis_calc, dis_transposed

# Short-and-wide shapes OpenCV's DIS crashed on (SIGSEGV, OpenCV 5.1: the box of a region along
# the image's bottom edge did, mid-run), their neighbours, tall-and-narrow and tiny ones.
SHAPES = [(12, 40), (15, 44), (15, 160), (16, 100), (16, 200), (16, 640), (24, 80), (31, 86), (31, 214),
          (12, 12), (15, 39), (16, 40), (31, 79), (32, 80), (32, 1000), (60, 12), (400, 16), (8, 8), (5, 30), (5, 300)]

_CHILD = """
import json, sys
import cv2, numpy as np
from rgs_edge.perception.dis_flow import dis_calc
cv2.setNumThreads(1)
tex = cv2.GaussianBlur(np.random.default_rng(0).integers(0, 256, (1100, 1100)).astype(np.uint8), (0, 0), 2.0)
out = {}
for h, w in json.loads(sys.argv[1]):
    a = np.ascontiguousarray(tex[10:10 + h, 10:10 + w])
    b = np.ascontiguousarray(tex[9:9 + h, 8:8 + w])  # a(y, x) = b(y + 1, x + 2)
    for name in ("FAST", "MEDIUM"):
        dis = cv2.DISOpticalFlow_create(getattr(cv2, "DISOPTICAL_FLOW_PRESET_" + name))
        f = dis_calc(dis, a, b)
        out[f"{h}x{w} {name}"] = [list(f.shape), float(np.median(f[..., 0])), float(np.median(f[..., 1]))]
print(json.dumps(out))
"""


def test_dis_runs_on_every_shape_and_measures_the_shift():
    # A crash inside OpenCV would take pytest with it: the flows run in a child process.
    r = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(SHAPES)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, f"DIS child process failed (rc {r.returncode}): {r.stderr[-2000:]}"
    out = json.loads(r.stdout)
    for key, (shape, dx, dy) in out.items():
        h, w = (int(v) for v in key.split()[0].split("x"))
        assert shape == [h, w, 2], key
        if min(h, w) >= 16:  # a few patches at least: the shift is measured
            assert abs(dx - 2) < 0.5 and abs(dy - 1) < 0.5, (key, dx, dy)


@pytest.mark.parametrize("shape", [(160, 214), (120, 160), (60, 70), (20, 60), (15, 39), (31, 79), (400, 16)])
def test_shapes_dis_handles_go_to_it_as_they_are(shape):
    assert not dis_transposed(*shape)


@pytest.mark.parametrize("shape", [(15, 40), (31, 80), (5, 300), (16, 640)])
def test_short_wide_shapes_go_transposed(shape):
    assert dis_transposed(*shape)


@pytest.mark.parametrize("shape", [(14, 80), (10, 10), (60, 80)])  # transposed, padded, as it is
def test_initial_flow_reaches_dis_on_every_shape(shape):
    """A 12 px periodic texture shifted 7 px: from zero DIS misses the shift (the stripes match
    near zero too), started from it DIS keeps it: the start flow went in, components unswapped."""
    h, w = shape
    xx = np.arange(w + 24)[None, :].repeat(h + 24, 0)
    tex = (127 + 80 * np.sin(2 * np.pi * xx / 12)).astype(np.uint8)
    a = np.ascontiguousarray(tex[12:12 + h, 12:12 + w])
    b = np.ascontiguousarray(tex[12:12 + h, 5:5 + w])  # b(x + 7) = a(x)
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    init = np.zeros((h, w, 2), np.float32)
    init[..., 0] = 7.0
    f = dis_calc(dis, a, b, init)
    assert f.shape == (h, w, 2)
    assert abs(np.median(f[..., 0]) - 7.0) < 1.0 and abs(np.median(f[..., 1])) < 1.0
    assert init[..., 0].min() == 7.0  # the caller's start flow is not written into
    fresh = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)  # DIS keeps its last flow
    assert abs(np.median(dis_calc(fresh, a, b)[..., 0]) - 7.0) > 3.0
