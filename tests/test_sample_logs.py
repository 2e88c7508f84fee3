"""The committed sample logs: small, made by the commands their README lists, and estimated
within issue 5's targets (headline window, % of body weight, per axis)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from conftest import BIPED

from cfest.cli import main
from cfest.config import load_config
from cfest.model import load_model
from cfest.pipeline import EstimateOptions, run_estimate
from cfest.scoring import score_estimate

SAMPLES = Path(__file__).parents[1] / "sample_logs"
JOGS = ("jog_0.5ms_realistic.mcap", "jog_1.0ms_realistic.mcap")


def readme_commands() -> dict[str, str]:
    """File name to the `cfest simulate` command the README lists for it."""
    text = (SAMPLES / "README.md").read_text()
    return dict(re.findall(r"\| `([^`]+\.mcap)` \|[^|]*\| `(cfest simulate [^`]+)` \|", text))


def test_every_sample_log_is_listed_with_its_command_and_small() -> None:
    """Each committed log has a README row with its command, and is under 5 MB."""
    commands = readme_commands()
    files = sorted(p.name for p in SAMPLES.glob("*.mcap"))
    assert files == sorted(commands) and len(files) >= 3
    for name in files:
        assert (SAMPLES / name).stat().st_size < 5_000_000, name
        assert commands[name].endswith(f"-o sample_logs/{name}")


def test_the_same_command_writes_the_same_bytes(tmp_path: Path) -> None:
    """A README command run twice writes byte-identical files (seeded noise, fixed stamps)."""
    command = shlex.split(readme_commands()[JOGS[0]])[1:]
    args = [a if a != f"sample_logs/{JOGS[0]}" else "" for a in command]
    first, second = tmp_path / "a.mcap", tmp_path / "b.mcap"
    duration = args.index("--duration") + 1
    args[duration] = "1.5"
    for out in (first, second):
        assert main([*args[:-1], str(out)]) == 0
    assert first.read_bytes() == second.read_bytes()


@pytest.mark.parametrize("name", JOGS)
def test_sample_jog_meets_the_estimator_targets(name: str) -> None:
    """Default options on the committed jogs: RMSE <= 0.5 % and max <= 2.5 % of weight, x and z."""
    robot = load_model(load_config(BIPED))
    flat = score_estimate(run_estimate(SAMPLES / name, robot, EstimateOptions())).flat()
    for target in ("headline.total", "single_stance.left_foot", "single_stance.right_foot"):
        for axis in "xz":
            assert flat[f"{target}.{axis}.rmse_pct"] <= 0.5, (
                target,
                axis,
                flat[f"{target}.{axis}.rmse_pct"],
            )
            assert flat[f"{target}.{axis}.max_abs_pct"] <= 2.5, (target, axis)


def test_keeping_the_first_state_matches_filtering_again() -> None:
    """On the 0.5 m/s jog the refined contact moves only stance ends: the first state is
    kept, and its forces are within 0.01 N of those of a state filtered again."""
    import numpy as np

    robot = load_model(load_config(BIPED))
    log = SAMPLES / JOGS[0]
    kept = run_estimate(log, robot, EstimateOptions(references=False))
    again = run_estimate(log, robot, EstimateOptions(references=False, refilter=True))
    assert np.array_equal(kept.forces.contact, again.forces.contact)
    assert not np.array_equal(kept.state.contact, kept.forces.contact)  # the first state
    assert np.array_equal(again.state.contact, again.forces.contact)  # filtered again
    assert not np.array_equal(kept.state.v, again.state.v)
    gap = np.abs(kept.forces.total_force_world - again.forces.total_force_world).max()
    assert 0 < gap < 0.01, gap


def test_detection_that_finds_no_stance_says_so() -> None:
    """Without switches, a jog's feet never look still (the accelerometer alone gives no
    forward speed): the estimate is all zero, and a note says why and what to map."""
    import numpy as np

    robot = load_model(load_config(BIPED))
    options = EstimateOptions(references=False, contact_source="detect")
    result = run_estimate(SAMPLES / JOGS[1], robot, options)
    assert not result.forces.contact.any()
    assert np.all(result.forces.total_force_world == 0)
    assert any("found no foot in stance" in note for note in result.notes), result.notes
    standing = run_estimate(SAMPLES / "bob_double_stance.mcap", robot, options)
    assert standing.forces.contact.any()  # some stance found: no such note
    assert not any("found no foot in stance" in note for note in standing.notes)


def test_the_readme_library_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's "As a library" code runs as printed (from the repository's root) and
    writes the table it says, with the estimate's total force in it."""
    import pandas as pd

    readme = (SAMPLES.parent / "README.md").read_text()
    code = re.search(r"## As a library\n+```python\n(.*?)```", readme, re.S).group(1)
    code = code.replace('"jog.parquet"', repr(str(tmp_path / "jog.parquet")))
    monkeypatch.chdir(SAMPLES.parent)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    table = pd.read_parquet(tmp_path / "jog.parquet")
    assert len(table) == len(scope["result"].forces) == 6000
    assert table["total_fz"].to_numpy() == pytest.approx(
        scope["result"].forces.total_force_world[:, 2], abs=0
    )
