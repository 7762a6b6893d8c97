"""experiments/make_results.py: the README's Results section and benchmarks/RESULTS.md are
what the script makes of the committed results/ and benchmark rows (so nothing in them was
typed by hand or left stale), and the targets table reads rows as documented, checked on
hand-made rows."""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "experiments"))
import make_results as M  # noqa: E402


def test_committed_results_are_what_make_results_writes(tmp_path):
    body, speed = M.render(figure_dir=str(tmp_path))
    readme = open(os.path.join(ROOT, "README.md")).read()
    block = M.RESULTS_BLOCK.search(readme)
    assert block, "README.md lost its <!-- results:begin/end --> markers"
    assert block.group(1) == body, "README Results are stale: run experiments/make_results.py"
    assert speed == open(os.path.join(ROOT, M.SPEED_FILE)).read(), \
        f"{M.SPEED_FILE} is stale: run experiments/make_results.py"
    # The comparison figures went where asked, and the README links results/compared/.
    assert sorted(os.listdir(tmp_path)), "no comparison figure drawn"
    assert "](results/compared/" in body


def _learner_row(card, matmul_tf, achieved_tf, seeds=64, sha="abc1234", dtype="float32"):
    return dict(name="agent_update", device_kind=card, seeds=seeds, dtype=dtype,
                precision="default", schedule="static", updates_per_s=300.0,
                matmul_tflops_f32=matmul_tf, achieved_tflops=achieved_tf,
                fraction_of_matmul=round(achieved_tf / matmul_tf, 3), git_sha=sha)


def test_gpu_learner_rows_divide_by_the_cards_best_matmul_rate():
    rows = [_learner_row("NVIDIA H200", 270.0, 54.0, sha="one"),
            _learner_row("NVIDIA H200", 120.0, 60.0, sha="two"),  # a slow reference timing
            _learner_row("NVIDIA H200", 200.0, 20.0, dtype="bfloat16"),  # its own dtype's best
            _learner_row("cpu (2 cores, x86_64)", 0.2, 0.1)]
    M.card_matmul_fraction(rows)
    assert [r.get("fraction_of_card_matmul") for r in rows] == [0.2, 0.222, 0.1, None]
    # The targets table takes the card's fraction: the slow timing's 0.5 does not count.
    line = next(x for x in M.targets_table(rows, {}) if "40% of the measured matmul" in x
                and "H200" in x)
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[3:5] == ["3", "0.222"] and cells[6:] == ["0.1", "no"], cells


@pytest.mark.parametrize("card, met", [("NVIDIA H100 80GB HBM3", "yes"), ("NVIDIA H200", "no")])
def test_a_target_named_for_an_h100_is_met_only_by_an_h100(card, met):
    rows = [_learner_row(card, 270.0, 54.0) | {"updates_per_s": u} for u in (240.0, 260.0)]
    line = next(x for x in M.targets_table(rows, {}) if ">= 250 updates/s" in x)
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[2:5] == [card, "2", "260"] and cells[6:] == ["240", met], cells
