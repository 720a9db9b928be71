"""Every policy and study by name, once: what each name trains, and the labels its runs carry.

Reading order: the first file of the experiment, after the method and the toy. A name is defined
here and referred to by its constant everywhere else; a run's label is built by the functions
below, and nothing reads a name back into horizons (a policy's horizons are `SPECS[name]`, a run
record's are its "horizons" field).
"""

from __future__ import annotations

from moh import horizons_from_stride

# ---------------------------------------------------------------------------------------
# The default run's policies: the paper's Fig. 1 and Table 1 settings
# ---------------------------------------------------------------------------------------

H5, H10, H20, H30, H40, H50 = "H=5", "H=10", "H=20", "H=30", "H=40", "H=50"
MOH3 = "MoH{10,20,30}"  # three horizons, stride 10
DENSE = "MoH{3..30}"  # ten horizons, stride 3: the paper's default mixture
POLICIES = [(H10, (10,)), (H20, (20,)), (H30, (30,)), (MOH3, (10, 20, 30)), (DENSE, horizons_from_stride(30, 3))]
SINGLES = (H10, H20, H30)
MATCHED_EXEC = 10  # DENSE also runs with fixed execution of 10, about what Algorithm 1 executes at its largest r


def fixed_label(name: str, n_exec: int) -> str:
    """A run of `name` with fixed execution of n_exec actions other than the run's --n-exec."""
    return f"{name} fixed {n_exec}"


def dynamic_label(name: str, r: float) -> str:
    """A run of `name` with Algorithm 1 at ratio r."""
    return f"{name} dynamic r={r}"


MATCHED = fixed_label(DENSE, MATCHED_EXEC)

# ---------------------------------------------------------------------------------------
# The studies' own policies (every other setting is the default run's)
# ---------------------------------------------------------------------------------------

NO_BAL = "MoH{3..30} without L_bal"
IDENTICAL = "MoH 10x{30}"
REWEIGHTED = "H=30 reweighted"
MEAN_FUSION = "MoH{3..30} mean fusion"
STUDY_POLICIES: dict[str, dict] = {
    IDENTICAL: {"horizons": (30,) * 10},  # ablations: ten identical horizons
    REWEIGHTED: {"horizons": (30,), "reweight_as": horizons_from_stride(30, 3)},  # ablations
    MEAN_FUSION: {"horizons": horizons_from_stride(30, 3), "fusion": "mean"},  # ablations
    NO_BAL: {"horizons": horizons_from_stride(30, 3), "lambda_bal": 0.0},  # ablations, gate-weights
    "MoH{5..30}": {"horizons": horizons_from_stride(30, 5)},  # density
    "MoH{2..30}": {"horizons": horizons_from_stride(30, 2)},  # density
    "MoH{1..30}": {"horizons": horizons_from_stride(30, 1)},  # density
    "MoH{1..10}": {"horizons": horizons_from_stride(10, 1)},  # max-horizon
    H50: {"horizons": (50,)},  # max-horizon
    "MoH{5..50}": {"horizons": horizons_from_stride(50, 5)},  # max-horizon
}

# (row label, policy name) of the three studies whose record is a table of policies
BASELINE = "baseline H=30"
ABLATIONS = [(BASELINE, H30), ("+MoH, 10 identical horizons (all 30)", IDENTICAL),
             ("+loss reweighting, no MoH", REWEIGHTED), ("+MoH, average fusion", MEAN_FUSION),
             ("+MoH without L_bal", NO_BAL), ("+MoH (full)", DENSE)]
DENSITY = [("H=30 (single)", H30), ("d=10 {10,20,30}", MOH3), ("d=5 {5,...,30}", "MoH{5..30}"),
           ("d=3 {3,...,30}", DENSE), ("d=2 {2,...,30}", "MoH{2..30}"), ("d=1 {1,...,30}", "MoH{1..30}")]
MAX_HORIZON = [(H10, H10), ("MoH{1,...,10}", "MoH{1..10}"), (H30, H30), ("MoH{3,...,30}", DENSE),
               (H50, H50), ("MoH{5,...,50}", "MoH{5..50}")]
ATE_POLICIES = [(H30, BASELINE), (DENSE, DENSE)]  # (policy, label) of the temporal-ensemble study
REGRESSION_POLICIES = (H10, H30, DENSE)


def ate_label(label: str) -> str:
    """A run of the temporal-ensemble study with CogACT's ensemble instead of fixed execution."""
    return f"{label} + ATE"


def regression_label(name: str) -> str:
    """A pi_reg run (one-step L1 regression) of `name`."""
    return f"pi_reg {name}"


# ---------------------------------------------------------------------------------------
# The scale study (ours): the single horizons and MoH{10,20,30} at each width and training length
# ---------------------------------------------------------------------------------------

# (label, run-level overrides of the policy), the default run's own first among the widths; then
# the under-trained contrast and the widest width at twice the steps
SCALE_POINTS = [("W=16", {"width": 16}), ("W=32", {}), ("W=64", {"width": 64}), ("W=128", {"width": 128}),
                ("W=32, 1/3 steps", {"steps_factor": 1 / 3}), ("W=128, 2x steps", {"width": 128, "steps_factor": 2})]
TWICE = "W=128, 2x steps"  # the plateau check of the widest point
SCALE_SINGLES, SCALE_MOH, SCALE_MEAN = SINGLES, MOH3, "MoH{10,20,30} mean fusion"
SCALE_MEAN_AT = ("W=64", "W=128")  # where average fusion runs beside the gate
TWICE_SEEDS = 3  # the twice-the-steps point trains the run's first three seeds only


def scale_points(selected: list[str] = ()) -> list[tuple[str, dict]]:
    """SCALE_POINTS, or those of them named in `selected` (--scale-points: a batch that fits a sitting)."""
    return [(p, o) for p, o in SCALE_POINTS if not selected or p in selected]


def scale_policies(point: str, overrides: dict) -> dict[str, str]:
    """base policy name -> the name it trains under at this scale point (the default run's at W=32)."""
    bases = [*SCALE_SINGLES, SCALE_MOH] + ([SCALE_MEAN] if point in SCALE_MEAN_AT else [])
    return {b: b if not overrides else f"{b} @{point}" for b in bases}


def at_point(base: str, point: str) -> str:
    """The label of the runs of base policy `base` at scale point `point`."""
    return f"{base} at {point}"


_BASE_SPECS = {**{n: {"horizons": hs} for n, hs in POLICIES}, SCALE_MEAN: {"horizons": (10, 20, 30), "fusion": "mean"}}
SCALE_POLICIES = {SCALE_MEAN: _BASE_SPECS[SCALE_MEAN]}
for _point, _over in SCALE_POINTS:
    for _base, _name in scale_policies(_point, _over).items():
        if _name != _base:
            _spec = _BASE_SPECS[_base]
            SCALE_POLICIES[_name] = {"horizons": _spec["horizons"], **_over,
                                     **{k: v for k, v in _spec.items() if k != "horizons"}}


def seeds_of(name: str, seeds: list[int]) -> list[int]:
    """The training seeds a study trains policy `name` on: all, but the first three at twice the steps."""
    return seeds[:TWICE_SEEDS] if SCALE_POLICIES.get(name, {}).get("steps_factor", 1) > 1 else seeds


# ---------------------------------------------------------------------------------------
# Every policy a run can train by name, and what each study trains
# ---------------------------------------------------------------------------------------

SPECS = {**{n: {"horizons": hs} for n, hs in POLICIES}, H5: {"horizons": (5,)}, H40: {"horizons": (40,)},
         **STUDY_POLICIES, **SCALE_POLICIES}

STUDY_NAMES = ("dynamic", "l1-error", "thresholds", "ate", "regression", "ablations", "density", "max-horizon",
               "gate-weights", "scale")
PAPER_STUDIES = STUDY_NAMES[:-1]  # --study all: the paper's nine; scale (ours, and the costliest) only when named

# (policy name, objective or None for --objective) each study needs trained
NEEDS = {"dynamic": [(DENSE, None)], "l1-error": [(n, None) for n in SINGLES], "thresholds": [(DENSE, None)],
         "ate": [(n, None) for n, _ in ATE_POLICIES],
         "regression": [(n, "regression") for n in REGRESSION_POLICIES],
         "ablations": [(n, None) for _, n in ABLATIONS], "density": [(n, None) for _, n in DENSITY],
         "max-horizon": [(n, None) for _, n in MAX_HORIZON], "gate-weights": [(DENSE, None), (NO_BAL, None)]}


def needs(study: str, selected_points: list[str] = ()) -> list[tuple[str, str | None]]:
    """NEEDS[study]; the scale study's from its points as they are now (a test may shorten them)."""
    if study == "scale":
        return [(n, None) for p, o in scale_points(selected_points) for n in scale_policies(p, o).values()]
    return NEEDS[study]
