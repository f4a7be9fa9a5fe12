"""The shared symmetry labels (pipeline/core/symmetry.py): parsing, normalization, groups, BOP."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from pipeline.core.symmetry import (
    STANDARD_NAMES,
    Symmetry,
    SymmetryError,
    axis_rotation,
    from_bop,
    parse_symmetry,
)

#: label → (order of the discrete group, number of continuous axes)
GROUP_SIZES = {
    "none": (1, 0), "y-half": (2, 0), "y-quarter": (4, 0), "box": (4, 0), "cube": (24, 0),
    "y-cone": (1, 1), "y-cylinder": (2, 1), "x-half": (2, 0), "z-quarter": (4, 0),
    "x-half+y-quarter+z-half": (8, 0),
}


def test_axis_rotation_is_right_handed():
    # +90° about z takes x to y, about x takes y to z, about y takes z to x
    assert np.allclose(axis_rotation("z", np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(axis_rotation("x", np.pi / 2) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(axis_rotation("y", np.pi / 2) @ [0, 0, 1], [1, 0, 0])
    R = axis_rotation(np.array([1.0, 2.0, 2.0]), 0.7)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R @ (np.array([1.0, 2.0, 2.0]) / 3.0), np.array([1.0, 2.0, 2.0]) / 3.0)


@pytest.mark.parametrize("label,axes", [
    ("none", ("none", "none", "none")), ("y-half", ("none", "half", "none")),
    ("y-quarter", ("none", "quarter", "none")), ("y-cone", ("none", "any", "none")),
    ("y-cylinder", ("half", "any", "half")), ("box", ("half", "half", "half")),
    ("cube", ("quarter", "quarter", "quarter")), ("sphere", ("any", "any", "any")),
    ("x-cylinder", ("any", "half", "half")), ("z-cone", ("none", "none", "any")),
])
def test_standard_names_parse_to_per_axis_form_and_back(label, axes):
    sym = parse_symmetry(label)
    assert (sym.x, sym.y, sym.z) == axes
    assert sym.name == label and str(sym) == label
    assert parse_symmetry(sym.name) == sym


@pytest.mark.parametrize("label,expected", [
    ("x-half+y-half", "box"),            # two flips imply the third
    ("y-any+x-half", "y-cylinder"),      # a flip across a continuous axis flips every perpendicular axis
    ("y-cone+z-half", "y-cylinder"),
    ("x-quarter+y-quarter", "cube"),
    ("y-quarter+x-half", "x-half+y-quarter+z-half"),
    ("x-quarter+y-any", "sphere"),       # the quarter turn carries y onto z: two continuous axes
    ("y-cone+x-cone", "sphere"),
    ("Y-Half", "y-half"), (" y-half ", "y-half"), ("", "none"), (None, "none"),
    ({"y": "any"}, "y-cone"), ({"x": "half", "z": "half"}, "box"),
])
def test_labels_normalize_to_the_group_they_generate(label, expected):
    assert parse_symmetry(label).name == expected


@pytest.mark.parametrize("bad", ["y-triple", "w-half", "cone", "y", "x-half+", 42])
def test_bad_labels_raise(bad):
    with pytest.raises(SymmetryError):
        parse_symmetry(bad)


def test_from_axes_rejects_unknown_keys_and_orders():
    with pytest.raises(SymmetryError):
        Symmetry.from_axes({"w": "half"})
    with pytest.raises(SymmetryError):
        Symmetry.from_axes({"y": "third"})


@pytest.mark.parametrize("label", sorted(GROUP_SIZES))
def test_group_sizes_and_closure(label):
    sym = parse_symmetry(label)
    n_disc, n_cont = GROUP_SIZES[label]
    D = sym.discrete_group()
    assert len(D) == n_disc and len(sym.continuous_axes) == n_cont
    assert np.allclose(D[0], np.eye(3))
    # proper rotations, pairwise distinct, closed under composition (finite groups)
    assert np.allclose(np.einsum("nij,nkj->nik", D, D), np.eye(3)[None], atol=1e-9)
    assert np.allclose(np.linalg.det(D), 1.0)
    for a, b in itertools.combinations(range(len(D)), 2):
        assert not np.allclose(D[a], D[b])
    if n_cont == 0:
        for A, B in itertools.product(D, D):
            assert any(np.allclose(A @ B, C, atol=1e-9) for C in D)


def test_continuous_groups_follow_bop_discretization():
    # bop_toolkit: n = ceil(pi / max_step) angles over the full turn
    assert len(parse_symmetry("y-cone").group(0.01)) == 315
    assert len(parse_symmetry("y-cylinder").group(0.01)) == 630
    G = parse_symmetry("y-cone").group(0.01)
    assert np.allclose(G @ [0, 1, 0], [0, 1, 0])  # every element keeps the axis
    angles = np.sort(np.mod(np.arctan2(G[:, 0, 2], G[:, 0, 0]), 2 * np.pi))
    assert np.allclose(np.diff(angles), 2 * np.pi / 315)


def test_to_bop_y_half_is_the_180_turn_in_mm_with_zero_translation():
    bop = parse_symmetry("y-half").to_bop()
    assert "symmetries_continuous" not in bop
    (flat,) = bop["symmetries_discrete"]
    T = np.asarray(flat).reshape(4, 4)
    assert np.allclose(T[:3, :3], np.diag([-1.0, 1.0, -1.0]))
    assert np.allclose(T[:3, 3], 0.0) and np.allclose(T[3], [0, 0, 0, 1])
    assert parse_symmetry("none").to_bop() == {}
    cyl = parse_symmetry("y-cylinder").to_bop()
    assert cyl["symmetries_continuous"] == [{"axis": [0.0, 1.0, 0.0], "offset": [0.0, 0.0, 0.0]}]
    assert len(cyl["symmetries_discrete"]) == 1
    assert np.allclose(np.asarray(cyl["symmetries_discrete"][0]).reshape(4, 4)[:3, :3], np.diag([1.0, -1.0, -1.0]))


@pytest.mark.parametrize("label", list(STANDARD_NAMES) + ["x-half", "z-quarter", "x-cone", "z-cylinder",
                                                          "x-half+y-quarter+z-half"])
def test_bop_round_trip(label):
    sym = parse_symmetry(label)
    bop = sym.to_bop()
    assert len(bop.get("symmetries_discrete", [])) == len(sym.discrete_group()) - 1
    assert from_bop(bop) == sym


def test_from_bop_reads_models_info_style_entries():
    # a BOP-style 90° about y written as -90° (row-major, mm translation ignored)
    T = np.eye(4)
    T[:3, :3] = axis_rotation("y", -np.pi / 2)
    T[:3, 3] = (0.0, 2.5, 0.0)
    assert from_bop({"symmetries_discrete": [T.reshape(-1).tolist()]}).name == "y-quarter"
    assert from_bop({"symmetries_continuous": [{"axis": [0, 0, -1], "offset": [0, 0, 0]}]}).name == "z-cone"
    assert from_bop({}).name == "none"
