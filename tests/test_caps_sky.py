"""render/capsky.py: the overcast sky's unoccluded irradiance of any face normal, against the
closed form (1 + cos t) / 2 for a face tilted by t (viewing.md section 4; the 48-direction
quadrature is within 5e-3 of it towards -y), the top = 1 exactly, and the normals of cap faces
from their planes against the faces' own corners (model/caps.py)."""

from __future__ import annotations

import numpy as np
import pytest

from compiler.model.caps import CAP_FACE0, ridges_for
from compiler.model.geometry import FACE_TOP, Grid
from compiler.render.capsky import face_normals, unoccluded_irradiance


@pytest.mark.parametrize("tilt", [0.0, 20.0, 40.0, 65.0, 90.0])
def test_tilted_face_gets_half_of_one_plus_cos(tilt):
    t = np.radians(tilt)
    n = np.array([0.0, -np.sin(t), np.cos(t)])
    e = float(unoccluded_irradiance(n))
    assert e == pytest.approx(0.5 * (1 + np.cos(t)), abs=5e-3)
    if tilt == 0.0:
        assert e == pytest.approx(1.0, abs=1e-12)
    assert not e == pytest.approx(0.5 * (1 + np.cos(t)) + 0.02, abs=5e-3)  # negative control


def test_cap_normals_are_the_faces_normals():
    g = Grid(8.0, 8.0, 4, 4, 1.0)
    s = ridges_for(g, np.full(g.shape, 1.0), np.zeros((*g.shape, 3)), 40.0, "y")
    normals = face_normals(s)
    for r, c in [(0, 0), (2, 3)]:
        for f in s.faces(r, c):
            assert np.allclose(normals[r * g.nx + c, f.kind], f.normal, atol=1e-12)
        assert {f.kind for f in s.faces(r, c)} >= {CAP_FACE0, CAP_FACE0 + 1}
        assert FACE_TOP not in {f.kind for f in s.faces(r, c)}
    e = unoccluded_irradiance(normals[0, CAP_FACE0])
    # a face looking towards -x: the 48-direction spiral is not symmetric in azimuth (0.8715)
    assert e == pytest.approx(0.5 * (1 + np.cos(np.radians(40.0))), abs=1.5e-2)
