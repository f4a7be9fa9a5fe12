"""The typed recipes (issue 20 §2): every key of the shipped YAML is declared once
(pipeline/planning/recipe_schema.py) and read back with the YAML's own values; unknown,
missing and bad keys are one line naming the file and the key; a template of one's own
changes keys of the shipped one; and numeric ``.get`` fallbacks, which shadowed the YAML,
do not come back (counted with :mod:`ast`)."""
from __future__ import annotations

import ast
import dataclasses
import typing
from pathlib import Path

import pytest
import yaml

from pipeline.core.errors import InputError
from pipeline.planning.benchmark import DEFAULT_TEMPLATE as BENCHMARK_YAML
from pipeline.planning.benchmark import benchmark_recipe, load_template, plan_benchmark
from pipeline.planning.dr import DEFAULT_TEMPLATE as DR_YAML
from pipeline.planning.dr import dr_recipe, load_dr_template
from pipeline.planning.recipe import recipe_of
from pipeline.planning.recipe_schema import BenchmarkRecipe, DRRecipe, RecipeSource, parse_recipe

REPO = Path(__file__).resolve().parents[1]


def _sections(cls) -> list:
    """``cls`` and every dataclass type its fields hold, depth first."""
    out = [cls]
    for tp in typing.get_type_hints(cls).values():
        if dataclasses.is_dataclass(tp):
            out += _sections(tp)
    return out


def _as_yaml(value):
    """A typed value as YAML reads it (tuples are lists; sections are mappings)."""
    if dataclasses.is_dataclass(value):
        return {f.name: _as_yaml(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [_as_yaml(v) for v in value]
    return value


@pytest.mark.parametrize(("path", "cls", "load"), [(BENCHMARK_YAML, BenchmarkRecipe, benchmark_recipe),
                                                   (DR_YAML, DRRecipe, dr_recipe)])
def test_the_typed_recipe_is_the_shipped_yaml(path, cls, load):
    """Every YAML key is a field and every field a YAML key, with the file's value (read
    here with PyYAML alone); no field has a default, so no value is written twice."""
    raw = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    recipe = load()
    assert isinstance(recipe, cls)
    assert _as_yaml(recipe) == raw
    for section in _sections(cls):
        for f in dataclasses.fields(section):
            assert f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING, \
                f"{section.__name__}.{f.name} has a default: the YAML holds the values"


def test_ints_stay_ints_and_numbers_become_floats():
    r = dr_recipe()
    assert r.placement.physics.to_dict() == yaml.safe_load(Path(DR_YAML).read_text())["placement"]["physics"]
    assert type(r.placement.physics.fps) is int and type(r.placement.physics.friction) is float
    assert type(benchmark_recipe(overrides={"camera.hfov_deg": 60}).camera.hfov_deg) is float


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "mine.yaml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.parametrize(("text", "message"), [
    ("distractors:\n  n: ten\n", "distractors.n: expected an integer >= 0, got 'ten'"),
    ("distractors:\n  count: 3\n", "distractors.count: unknown key (known: n, bop_share"),
    ("occluders:\n  n: 3\n", "occluders: unknown key (known: protocol"),
    ("views:\n  fill: [0.9, 0.5]\n", "views.fill: expected a pair of numbers, each in (0, 1], with lo <= hi, "
                                     "got [0.9, 0.5]"),
    ("views:\n  n_views: 1001\n", "views.n_views: expected an integer in [1, 1000], got 1001"),
    ("placement:\n  mode: fly\n", "placement.mode: expected one of physics, separated, got 'fly'"),
    ("room:\n  walls: yes please\n", "room.walls: expected true or false, got 'yes please'"),
    ("room:\n  materials: [wood, velvet]\n", "room.materials: expected a non-empty list of strings, each one of"),
    ("lights:\n  kinds: [area]\n", "lights.kind_weights: expected one weight per kind (1), got 2"),
    ("camera:\n  clip_end: 0.001\n", "camera.clip_end: must exceed clip_start 0.01 m, got 0.001"),
    ("placement:\n  physics:\n    fps: 0\n", "placement.physics.fps: expected an integer >= 1, got 0"),
])
def test_a_bad_template_is_one_line_naming_the_file_and_the_key(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as e:
        load_dr_template(path)
    assert e.value.path == str(path) and message in e.value.problem
    assert str(e.value).startswith(f"{path}: ") and "\n" not in str(e.value)


def test_a_template_of_ones_own_changes_keys_of_the_shipped_one(tmp_path):
    shipped = load_template()
    mine = load_template(_write(tmp_path, "seed: 7\nviews:\n  n_views: 3\n"))
    assert mine["seed"] == 7 and mine["views"]["n_views"] == 3
    # everything else is the shipped recipe, in its order (plans record the template)
    assert list(mine) == list(shipped) and mine["views"]["fill"] == shipped["views"]["fill"]
    assert {k: v for k, v in mine.items() if k not in ("seed", "views")} == \
        {k: v for k, v in shipped.items() if k not in ("seed", "views")}
    # the typed recipe of that template has the change and the shipped rest
    r = benchmark_recipe(mine)
    assert (r.seed, r.views.n_views, r.views.n_candidates) == (7, 3, shipped["views"]["n_candidates"])


def test_an_override_is_named_as_one(tmp_path):
    cat = tmp_path / "no-catalog-needed"
    with pytest.raises(InputError) as e:
        plan_benchmark(cat, overrides={"visibility.levels": [1.0, 1.5]})
    assert e.value.path is None
    assert e.value.problem.startswith("visibility.levels (override): expected a non-empty list of numbers, "
                                      "each in (0, 1], got [1.0, 1.5]")
    with pytest.raises(InputError, match=r"views\.n_viewz \(override\): unknown key \(known: n_candidates, "):
        benchmark_recipe(overrides={"views.n_viewz": 3})


def test_a_recorded_template_names_its_dataset(tmp_path):
    bad = {**load_template(), "seed": "zero"}
    with pytest.raises(InputError) as e:
        parse_recipe(bad, RecipeSource(tmp_path / "dataset.json", "parameters"))
    assert str(e.value) == f"{tmp_path / 'dataset.json'}: parameters.seed: expected an integer, got 'zero'"
    with pytest.raises(InputError, match="protocol: expected one of objaversepose-benchmark"):
        parse_recipe({**bad, "protocol": "onepose-dr"}, kind=BenchmarkRecipe)


def test_a_recorded_template_of_an_older_poseforge_types_over_the_shipped_one():
    old = load_template()
    del old["records"]  # plans written before the records section
    assert recipe_of(old).records == benchmark_recipe().records
    with pytest.raises(InputError, match="protocol: expected one of"):
        recipe_of({**old, "protocol": "bop-challenge"})


# --- numeric .get fallbacks ----------------------------------------------------------------
#: Where they are counted (the issue's count: 49 there, 30 of them in planning/dr.py).
FALLBACK_AREAS = ("pipeline/planning", "pipeline/bop", "pipeline/jobs")
MAX_FALLBACKS = 5
#: The numeric fallbacks that remain, each for a value no recipe holds, with why.
EXPLAINED = {
    ("pipeline/bop/reader.py", "self.camera.get(schema.DEPTH_SCALE, 1.0)"):
        "a BOP dataset of another tool may leave depth_scale out of camera.json: BOP's depth is then in mm",
    ("pipeline/bop/writer.py", "tags.get('occlusion_level', 0.0)"):
        "DR frames plan no occluder, so their specs carry no occlusion_level: the planned occlusion is none",
    ("pipeline/jobs/ray_backend.py", "self.ray.cluster_resources().get('GPU', 0.0)"):
        "Ray leaves resources a cluster does not have out of cluster_resources(): no GPU key means no GPU",
}


def _numeric(node: ast.AST) -> bool:
    """A number literal (also negative, ``float("inf")``) or a list / tuple of them."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, (int, float)) and not isinstance(node.value, bool)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        return _numeric(node.operand)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("float", "int"):
        return len(node.args) == 1 and isinstance(node.args[0], ast.Constant)
    if isinstance(node, (ast.Tuple, ast.List)):
        return bool(node.elts) and all(_numeric(e) for e in node.elts)
    return False


def _is_get(node: ast.AST) -> bool:
    return isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get"


def numeric_fallbacks(source: str) -> list[str]:
    """``m.get(key, <number>)`` and ``m.get(key) or <number>`` in ``source``, as source text."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if _is_get(node) and len(node.args) >= 2 and _numeric(node.args[1]):
            found.append(ast.unparse(node))
        elif isinstance(node, ast.BoolOp) and isinstance(node.op, ast.Or) and _is_get(node.values[0]) \
                and any(_numeric(v) for v in node.values[1:]):
            found.append(ast.unparse(node))
    return found


def test_the_counter_finds_every_form():
    src = ("a = d.get('x', 0.05)\nb = d.get('y', -1)\nc = d.get('z') or 0.0\ne = d.get('w', float('inf'))\n"
           "f = d.get('v', (0.5, 2.0))\ng = d.get('u', 'ideal')\nh = d.get('t')\ni = d.get('s', [])\n")
    assert numeric_fallbacks(src) == ["d.get('x', 0.05)", "d.get('y', -1)", "d.get('z') or 0.0",
                                      "d.get('w', float('inf'))", "d.get('v', (0.5, 2.0))"]


def test_numeric_get_fallbacks_stay_few_and_explained():
    found = [(str(p.relative_to(REPO)), text) for area in FALLBACK_AREAS
             for p in sorted((REPO / area).rglob("*.py")) for text in numeric_fallbacks(p.read_text(encoding="utf-8"))]
    assert len(found) <= MAX_FALLBACKS, f"{len(found)} numeric .get fallbacks (at most {MAX_FALLBACKS}): {found}"
    unexplained = [f for f in found if f not in EXPLAINED]
    assert not unexplained, ("a recipe value belongs in the typed recipe (planning/recipe_schema.py), a file's "
                             f"field in its schema; else explain it in EXPLAINED: {unexplained}")
