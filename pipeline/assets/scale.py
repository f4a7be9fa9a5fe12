"""Metric scale of a model, and how it was decided.

:func:`decide_scale` turns the model's largest canonical extent in source units into a
factor ``s`` (source units → metres) and says which rule gave it, in order:

1. ``manual-factor`` / ``manual-size`` — the user's factor or target largest extent.
2. ``category-prior`` — the category has a size prior (:data:`CATEGORY_SIZE_PRIORS`) and
   the size in the file's units (metres for glTF, else metres after the unit guess) is
   outside the prior's plausible range (÷/× :data:`PRIOR_TOLERANCE`): the model is scaled to
   the prior's typical size. Objaverse GLBs claim metres but are often normalized to a
   unit box, so for a known category the prior beats the file's claim.
3. ``declared-metres`` — the format declares metres (glTF by spec) and the size is plausible
   (:data:`PLAUSIBLE_M`), or the category prior agrees with it.
4. ``unit-guess`` — the raw size is absurd as metres (or the format has no unit and the size
   is not plausible): the power of ten (mm, cm, dm, m, dam, hm, km) that brings the size
   closest to :data:`TYPICAL_OBJECT_M` in log scale.
5. ``as-is`` — a unitless file whose size is plausible in metres.

Every decision that changed the file's own numbers, or kept absurd ones, adds a warning.

A category prior also says which extent is usually vertical (:data:`CATEGORY_VERTICAL`:
bottles are ``tall``, their height the longest extent; plates ``flat``, their height the
shortest). :func:`vertical_prior` prefers what the category's reviewed members show
(:func:`vertical_of_sizes` over their canonical sizes) to the table; the canonical-frame
proposal uses it where the file declares no up
(:func:`pipeline.assets.canonicalize.propose_canonical`).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

#: Plausible largest extent of a catalog object, metres (a grain of rice .. a car).
PLAUSIBLE_M = (0.005, 10.0)
#: Largest extent the unit guess aims for, metres (a tabletop object).
TYPICAL_OBJECT_M = 0.3
#: A prior accepts sizes within this factor of its typical size.
PRIOR_TOLERANCE = 3.0
#: Candidate unit factors of the unit guess: name → metres per unit.
UNIT_FACTORS = {"mm": 1e-3, "cm": 1e-2, "dm": 1e-1, "m": 1.0, "dam": 1e1, "hm": 1e2, "km": 1e3}

#: Typical largest extent (m) per category: LVIS names as used by Objaverse-LVIS /
#: ObjaversePose (underscores), plus common synonyms. Rough medians of real objects.
CATEGORY_SIZE_PRIORS: dict[str, float] = {
    "apple": 0.08, "avocado": 0.1, "ball": 0.22, "banana": 0.2, "baseball_bat": 0.85,
    "basket": 0.4, "bowl": 0.16, "bottle": 0.25, "beer_bottle": 0.23, "wine_bottle": 0.3,
    "water_bottle": 0.23, "box": 0.3, "bucket": 0.3, "can": 0.12, "beer_can": 0.12,
    "soda_can": 0.12, "candle": 0.15, "cap_(headwear)": 0.25, "chair": 0.9, "armchair": 0.9,
    "clock": 0.3, "alarm_clock": 0.15, "cup": 0.1, "cellular_telephone": 0.15,
    "mobile_phone": 0.15, "teapot": 0.25, "kettle": 0.25, "knife": 0.25, "fork": 0.19,
    "spoon": 0.17, "mug": 0.12, "coffee_mug": 0.12, "laptop_computer": 0.35, "laptop": 0.35,
    "computer_keyboard": 0.45, "mouse_(computer_equipment)": 0.11, "headphone": 0.2,
    "camera": 0.13, "lamp": 0.5, "table_lamp": 0.5, "lightbulb": 0.12, "flowerpot": 0.2,
    "vase": 0.3, "plate": 0.26, "pan_(for_cooking)": 0.45, "frying_pan": 0.45, "pot": 0.3,
    "saucepan": 0.35, "scissors": 0.2, "screwdriver": 0.2, "hammer": 0.33, "wrench": 0.25,
    "drill": 0.25, "power_drill": 0.25, "shoe": 0.28, "sneaker": 0.28, "boot": 0.35,
    "book": 0.24, "backpack": 0.45, "handbag": 0.35, "suitcase": 0.65, "hat": 0.3,
    "helmet": 0.3, "guitar": 1.0, "teddy_bear": 0.35, "toy": 0.2, "doll": 0.3,
    "remote_control": 0.2, "television_set": 1.0, "monitor_(computer_equipment)": 0.6, "computer_monitor": 0.6,
    "monitor": 0.6, "stool": 0.6, "bench": 1.4, "sofa": 2.0, "table": 1.2, "desk": 1.3,
    "bed": 2.0, "car_(automobile)": 4.5, "bicycle": 1.7, "motorcycle": 2.1, "truck": 7.0,
    "toilet": 0.7, "bathtub": 1.6, "sink": 0.55, "faucet": 0.25, "piano": 1.5,
    "pillow": 0.5, "towel": 0.6, "umbrella": 0.9, "watch": 0.05, "wristwatch": 0.05,
    "glass_(drink_container)": 0.14, "wineglass": 0.2, "jar": 0.15, "pitcher_(vessel_for_liquid)": 0.25,
    "toothbrush": 0.19, "comb": 0.18, "hair_dryer": 0.25, "sunglasses": 0.15, "eyeglasses": 0.14,
    "pen": 0.14, "pencil": 0.18, "marker": 0.14, "stapler": 0.15, "calculator": 0.16,
    "tennis_racket": 0.68, "skateboard": 0.8, "bird": 0.2, "dog": 0.7, "cat": 0.45,
    "horse": 2.2, "elephant": 5.0, "dinosaur": 1.0, "figurine": 0.2, "statue_(sculpture)": 0.5,
    "trophy_cup": 0.3, "pumpkin": 0.3, "mushroom": 0.1, "pineapple": 0.3, "orange_(fruit)": 0.08,
    "lemon": 0.08, "strawberry": 0.04, "tomato": 0.08, "carrot": 0.18, "potato": 0.1,
    "cake": 0.25, "donut": 0.1, "sandwich": 0.12, "hamburger": 0.12, "pizza": 0.3,
    "bread": 0.25, "cookie": 0.07, "egg": 0.06, "shield": 0.7, "sword": 1.0, "gun": 0.25,
    "rifle": 1.0, "crown": 0.2, "ring": 0.02, "necklace": 0.3, "key": 0.06, "lock": 0.08,
    "padlock": 0.08, "shovel": 1.0, "axe": 0.7, "barrel": 0.9, "crate": 0.5, "trash_can": 0.7,
    "cabinet": 1.2, "bookcase": 1.8, "shelf": 1.0, "tray": 0.4, "cutting_board": 0.4,
    "teacup": 0.09, "saucer": 0.15, "dumbbell": 0.35, "football": 0.28, "basketball": 0.24,
    "soccer_ball": 0.22, "tennis_ball": 0.067, "golf_ball": 0.043, "die": 0.016, "dice": 0.016,
    "sculpture": 0.5, "robot": 0.5, "shoe_box": 0.35, "cardboard_box": 0.4, "speaker": 0.3,
    "loudspeaker": 0.3, "microphone": 0.2, "fan": 0.45, "printer": 0.45, "microwave_oven": 0.5,
    "toaster": 0.3, "blender": 0.4, "refrigerator": 1.8, "washing_machine": 0.85, "drum": 0.5,
    "violin": 0.6, "trumpet": 0.5, "flashlight": 0.2, "battery": 0.05, "plastic_bag": 0.4,
    "tissue_box": 0.24, "soap": 0.09, "sponge": 0.11, "shampoo": 0.2, "spray_can": 0.2,
    "toolbox": 0.45, "tape_(sticky_cloth_or_paper)": 0.1, "glove": 0.25, "sock": 0.25,
    "cereal_box": 0.3, "milk_carton": 0.25, "carton": 0.25, "thermos_bottle": 0.3,
}

#: Which extent is usually vertical: ``tall`` (the height is the longest extent) or
#: ``flat`` (the shortest), for categories where nearly every instance agrees (LVIS names,
#: as :data:`CATEGORY_SIZE_PRIORS`). Categories whose instances stand either way (books,
#: jars, mugs with a wide handle) have none.
CATEGORY_VERTICAL: dict[str, str] = {
    **{name: "tall" for name in (
        "bottle", "beer_bottle", "wine_bottle", "water_bottle", "thermos_bottle", "can", "beer_can", "soda_can",
        "spray_can", "candle", "vase", "lamp", "table_lamp", "glass_(drink_container)", "wineglass", "trophy_cup",
        "trash_can", "bookcase", "refrigerator", "shampoo", "cereal_box", "milk_carton", "carton", "chair")},
    **{name: "flat" for name in (
        "plate", "saucer", "tray", "cutting_board", "computer_keyboard", "pizza", "cookie", "cellular_telephone",
        "mobile_phone", "remote_control", "mouse_(computer_equipment)", "skateboard")},
}
#: The vertical roles a prior can give.
VERTICAL_ROLES = ("tall", "flat")
#: Share of reviewed members that must agree for them to set the category's vertical role.
MEMBERS_AGREE = 0.75


@dataclass
class ScaleDecision:
    """``factor``: metres per source unit; ``method``: the rule used (see the module);
    ``raw_size``: largest extent in source units; ``size_m``: after scaling."""

    factor: float
    method: str
    raw_size: float
    size_m: float
    unit: str | None = None
    prior_m: float | None = None
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        out = {"factor": self.factor, "method": self.method, "raw_size": self.raw_size, "size_m": self.size_m}
        if self.unit is not None:
            out["unit"] = self.unit
        if self.prior_m is not None:
            out["prior_m"] = self.prior_m
        return out


def category_name(category: str) -> str:
    """The table key of ``category``: lower case, spaces and hyphens as underscores."""
    return category.strip().lower().replace(" ", "_").replace("-", "_")


def category_prior(category: str | None) -> float | None:
    """Typical largest extent (m) of ``category`` or ``None``; case and spaces ignored."""
    if not category:
        return None
    return CATEGORY_SIZE_PRIORS.get(category_name(category))


def category_vertical(category: str | None) -> str | None:
    """``"tall"``, ``"flat"`` or ``None``: the usually vertical extent of ``category``
    (:data:`CATEGORY_VERTICAL`); case and spaces ignored."""
    if not category:
        return None
    return CATEGORY_VERTICAL.get(category_name(category))


@dataclass(frozen=True)
class VerticalPrior:
    """Which extent of a model is usually vertical: ``role`` ``"tall"`` (its height is
    the longest extent) or ``"flat"`` (the shortest); ``by``: where that comes from, for
    reason texts (``"the bottle category's prior"``, ``"3 reviewed bottle models"``)."""

    role: str
    by: str

    def __post_init__(self):
        if self.role not in VERTICAL_ROLES:
            raise ValueError(f"vertical role must be one of {VERTICAL_ROLES}, not {self.role!r}")

    def to_dict(self) -> dict:
        return {"role": self.role, "by": self.by}


def vertical_of_sizes(sizes: Iterable[Sequence[float]], agree: float = MEMBERS_AGREE) -> str | None:
    """The vertical role that canonical sizes ``(x, y, z)`` (m, y up) show: ``"tall"``
    when at least ``agree`` of them have y as their longest extent, ``"flat"`` when as
    many have it the shortest, else ``None`` (also for no sizes)."""
    rows = [tuple(float(v) for v in s) for s in sizes]
    if not rows:
        return None
    tall = sum(r[1] >= max(r) for r in rows) / len(rows)
    flat = sum(r[1] <= min(r) for r in rows) / len(rows)
    return "tall" if tall >= agree else ("flat" if flat >= agree else None)


def members_vertical(category: str, reviewed_sizes: Sequence[Sequence[float]]) -> VerticalPrior | None:
    """The :class:`VerticalPrior` the canonical sizes of a category's reviewed members
    show (:func:`vertical_of_sizes`), or ``None`` where they disagree (or there are none)."""
    role = vertical_of_sizes(reviewed_sizes)
    if role is None:
        return None
    n = len(reviewed_sizes)
    return VerticalPrior(role, f"{n} reviewed {category} model{'s' if n != 1 else ''}")


def vertical_prior(category: str | None, reviewed_sizes: Sequence[Sequence[float]] = ()) -> VerticalPrior | None:
    """The :class:`VerticalPrior` of ``category``: what its reviewed members show
    (:func:`members_vertical`) when they agree, else the table's
    (:func:`category_vertical`), else ``None``."""
    if not category:
        return None
    members = members_vertical(category, reviewed_sizes)
    if members is not None:
        return members
    role = category_vertical(category)
    return None if role is None else VerticalPrior(role, f"the {category} category's prior")


def is_plausible(size_m: float) -> bool:
    return PLAUSIBLE_M[0] <= size_m <= PLAUSIBLE_M[1]


def guess_unit(raw_size: float) -> tuple[str, float]:
    """The unit (name, metres per unit) that brings ``raw_size`` closest to
    :data:`TYPICAL_OBJECT_M` in log scale; ties go to the smaller unit."""
    best = min(UNIT_FACTORS.items(), key=lambda kv: (abs(math.log10(raw_size * kv[1] / TYPICAL_OBJECT_M)), kv[1]))
    return best


def decide_scale(
    raw_size: float,
    *,
    declared_unit: str | None = None,
    category: str | None = None,
    factor: float | None = None,
    size_m: float | None = None,
) -> ScaleDecision:
    """Decide the metric scale of a model whose largest extent is ``raw_size`` source units.

    ``declared_unit``: ``"m"`` when the format says metres, else ``None``;
    ``factor``: manual metres per unit; ``size_m``: manual largest extent (m).
    """
    if not (raw_size > 0 and math.isfinite(raw_size)):
        raise ValueError(f"raw size must be positive and finite, not {raw_size!r}")
    if factor is not None:
        if not factor > 0:
            raise ValueError(f"scale factor must be positive, not {factor!r}")
        return ScaleDecision(float(factor), "manual-factor", raw_size, raw_size * factor)
    if size_m is not None:
        if not size_m > 0:
            raise ValueError(f"size must be positive, not {size_m!r}")
        return ScaleDecision(size_m / raw_size, "manual-size", raw_size, float(size_m))

    warnings: list[str] = []
    if declared_unit == "m":
        base, unit = 1.0, "m"
        if not is_plausible(raw_size):
            unit, base = guess_unit(raw_size)
            warnings.append(f"absurd size {raw_size:.4g} m for metres; unit guessed as {unit}")
    else:
        base, unit = 1.0, None
        if not is_plausible(raw_size):
            unit, base = guess_unit(raw_size)
            warnings.append(f"no unit in file and size {raw_size:.4g} is implausible as metres; unit guessed as {unit}")

    prior = category_prior(category)
    if prior is not None:
        size = raw_size * base
        if prior / PRIOR_TOLERANCE <= size <= prior * PRIOR_TOLERANCE:
            method = "declared-metres" if declared_unit == "m" and base == 1.0 else ("unit-guess" if warnings else "as-is")
            return ScaleDecision(base, method, raw_size, size, unit=unit, prior_m=prior, warnings=warnings)
        f = prior / raw_size
        return ScaleDecision(
            f, "category-prior", raw_size, prior, unit=unit, prior_m=prior,
            warnings=[f"size {size:.4g} m implausible for a {category} (prior {prior:g} m); scaled to the prior"],
        )
    if warnings:
        return ScaleDecision(base, "unit-guess", raw_size, raw_size * base, unit=unit, warnings=warnings)
    if declared_unit == "m":
        return ScaleDecision(1.0, "declared-metres", raw_size, raw_size, unit="m")
    return ScaleDecision(1.0, "as-is", raw_size, raw_size)
