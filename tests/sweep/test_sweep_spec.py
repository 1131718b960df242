"""Spec loading, validation and grid expansion (no runs executed)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
import yaml
from sweep_helpers import small_spec

from stereotrack.sweep.overrides import pipeline_config, split_run
from stereotrack.sweep.spec import SpecError, fix_keys, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[2]


def test_grid_is_the_product_and_runs_multiply_it() -> None:
    raw = small_spec()
    raw["grid"]["refine"] = ["none", "plane", "auto"]
    raw["runs"] = [{"sgbm.z_max_m": 1.5}, {"sgbm.z_max_m": 2.5}]
    runs = parse_spec(raw).expand()
    expected = [
        {"scenario": s, "seed": d, "refine": r, "sgbm.z_max_m": z}
        for s, d, r in itertools.product(["apple", "bottle"], [0, 1], ["none", "plane", "auto"])
        for z in (1.5, 2.5)
    ]
    assert [r.overrides for r in runs] == expected
    assert len({r.run_id for r in runs}) == len(expected)
    # the merged run keys: base under the overrides
    assert runs[0].config == {**raw["base"], **expected[0]}


def test_run_ids_are_stable_and_change_with_what_determines_the_result() -> None:
    a = [r.run_id for r in parse_spec(small_spec()).expand()]
    assert a == [r.run_id for r in parse_spec(small_spec()).expand()]
    other = small_spec(hook="sweep_hooks:slow")
    other["resources"] = {"cpus": 2}  # where and how a run executes does not change its result
    assert [r.run_id for r in parse_spec(other).expand()] == a
    changed = small_spec()
    changed["base"]["frames"] = 5  # a result computed with other run keys is never reused by --resume
    b = [r.run_id for r in parse_spec(changed).expand()]
    assert not set(a) & set(b)
    assert [x.rsplit("-", 1)[0] for x in a] == [x.rsplit("-", 1)[0] for x in b]  # same readable slugs
    fewer = small_spec()
    fewer["eval"] = ["seg"]
    assert not set(a) & {r.run_id for r in parse_spec(fewer).expand()}


def test_overrides_build_the_pipeline_config() -> None:
    plan = split_run(
        {
            "scenario": "apple",
            "frames": 4,
            "resolution": "320x180",
            "refine": "plane",
            "sam2.image_size": 512,
            "eval.seg.only": ["apple"],
            "prompts": "gt",
        },
        ("seg",),
    )
    assert plan.synth == {"scenario": "apple", "frames": 4, "resolution": (320, 180)}
    assert plan.evals == {"seg": {"only": ["apple"]}}
    cfg = pipeline_config(plan.pipeline)
    assert cfg.refine == "plane" and cfg.sam2.image_size == 512 and cfg.tracker == "classical"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"base": {"trackr": "classical", "scenario": "apple", "prompts": "gt"}}, "unknown run key 'trackr'"),
        ({"eval": ["seg", "speed"]}, "unknown evaluation(s) ['speed']"),
        ({"grid": {"scenario": ["apple", "pear"]}}, "pear"),
        ({"grid": {"scenario": "apple"}}, "grid.scenario: expected a non-empty list"),
        ({"base": {"scenario": "apple", "resolution": "big", "prompts": "gt"}}, "resolution 'big'"),
        ({"base": {"scenario": "apple"}}, "needs prompts: gt"),
        (
            {"base": {"scenario": "apple", "prompts": "gt", "eval.seg.bogus": 1}},
            "unknown option 'bogus' of eval seg",
        ),
        ({"resources": {"cpus": 0}}, "resources.cpus must be > 0"),
        ({"colour": "red"}, "unknown key(s) ['colour']"),
    ],
)
def test_bad_specs_fail_naming_the_problem(change: dict, message: str) -> None:
    raw = small_spec()
    raw.update(change)
    if "grid" in change and "seed" not in change["grid"]:
        raw["grid"] = change["grid"]
    with pytest.raises(SpecError) as err:
        parse_spec(raw, "bad.yaml")
    assert message in str(err.value) and "bad.yaml" in str(err.value)


def test_missing_or_invalid_spec_file(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="sweep spec not found"):
        load_spec(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: [unclosed\n")
    with pytest.raises(SpecError, match="not valid YAML"):
        load_spec(bad)


def test_fix_keys_pins_a_key_in_every_run() -> None:
    raw = small_spec()
    raw["studies"] = {
        "a": {},
        "b": {"base": {"frames": 9}, "grid": {"scenario": ["apple"], "seed": [0, 1, 2]}},
    }
    spec = parse_spec(fix_keys(raw, {"seed": 7, "frames": 2}))
    runs = spec.expand()
    assert {r.config["seed"] for r in runs} == {7} and {r.config["frames"] for r in runs} == {2}
    assert [len([r for r in runs if r.study == s]) for s in ("a", "b")] == [2, 1]


def _grid_size(grid: dict, runs: list | None) -> int:
    return math.prod(len(v) for v in grid.values()) * max(1, len(runs or []))


def test_thesis_spec_expands_to_its_three_studies() -> None:
    path = ROOT / "sweeps" / "thesis.yaml"
    raw = yaml.safe_load(path.read_text())
    spec = load_spec(path)
    runs = spec.expand()
    for name, study in raw["studies"].items():
        mine = [r for r in runs if r.study == name]
        assert len(mine) == _grid_size(study["grid"], study.get("runs")), name
    t51 = [r for r in runs if r.study == "table-5.1"]
    assert {r.config["scenario"] for r in t51} == {
        "apple",
        "bottle",
        "controller-dark",
        "cup-dark",
        "fruit-1",
        "fruit-2",
        "fruit-3",
    }
    assert {r.config["resolution"] for r in runs} == {"1280x720", "1920x1080"}
    assert {r.config["tracker"] for r in runs} == {"classical"}
    # the one-line switch to SAM2 validates too, and asks for a GPU per tracking run
    from stereotrack.sweep.driver import _jobs

    sam2 = load_spec(path, {"tracker": "sam2"})
    jobs = _jobs(sam2.expand())
    assert {j.gpus for j in jobs if j.run.study != "figure-5.2"} == {1.0}
    assert {j.gpus for j in jobs if j.run.study == "figure-5.2"} == {0.0}
    assert {j.gpus for j in _jobs(runs)} == {0.0}


class _FakeRay:
    """Just enough of Ray's API for the scheduling checks that happen before any task is submitted."""

    def __init__(self, cpus: float, gpus: float) -> None:
        self.res = {"CPU": cpus, "GPU": gpus}
        self.submitted: list[object] = []

    def cluster_resources(self) -> dict[str, float]:
        return self.res

    def remote(self, fn: object) -> object:
        fake = self

        class Task:
            def options(self, **kw: object) -> Task:
                return self

            def remote(self, *args: object) -> object:
                fake.submitted.append(args)
                raise AssertionError("a run that cannot fit must not be submitted")

        return Task()


def test_a_run_the_cluster_cannot_hold_fails_at_once_naming_the_fix(tmp_path: Path) -> None:
    from stereotrack.sweep.backends import RaySession
    from stereotrack.sweep.driver import _jobs

    raw = small_spec(seeds=(0,))
    raw["base"]["tracker"] = "sam2"  # gpus: auto -> 1 GPU per run
    raw["resources"] = {"gpus": "auto"}
    jobs = _jobs(parse_spec(raw).expand())
    assert {j.gpus for j in jobs} == {1.0}
    session = object.__new__(RaySession)
    session.ray = _FakeRay(cpus=2, gpus=0)
    records = list(session.run(jobs, tmp_path, None, lambda kind, run: None))
    assert [r["status"] for r in records] == ["failed", "failed"]
    assert "needs 1 CPU and 1 GPU but the Ray cluster has 2 CPU / 0 GPU" in records[0]["error"]
    assert "resources.gpus: 0" in records[0]["error"]
