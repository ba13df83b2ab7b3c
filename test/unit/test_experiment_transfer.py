"""`hdif experiment transfer`: run plan, result rows and tables, the doc markers, dispatch and errors."""

import csv

import pytest

from hdif.experiments import learning as ex

REPO_MODEL = "models/dense_sim_atv"


def test_plan_pairs_seeds_then_subsets_then_sweep_without_the_main_lr():
    runs = ex.transfer_plan([0, 1], 1e-4, 3e-4, sweep_lrs=[3e-5, 1e-4, 3e-4], sweep_seed=0, subsets=[500])
    assert [(r["group"], r["seed"], r["lr"], r["subset"]) for r in runs] == [
        ("finetune", 0, 1e-4, None),
        ("scratch", 0, 3e-4, None),
        ("finetune", 1, 1e-4, None),
        ("scratch", 1, 3e-4, None),
        ("finetune-n500", 0, 1e-4, 500),
        ("scratch-n500", 0, 3e-4, 500),
        ("finetune-n500", 1, 1e-4, 500),
        ("scratch-n500", 1, 3e-4, 500),
        ("finetune-lr3e-05", 0, 3e-5, None),
        ("finetune-lr0.0003", 0, 3e-4, None),
    ]
    assert {r["init"] for r in runs if r["group"].startswith("finetune")} == {"atv"}
    assert runs[4]["label"] == "fine-tuned (500 windows)"


def _res(val, epochs=2):
    return {"train_mse": 0.01, "val_mse": val, "epochs": epochs}


def _rows():
    runs = ex.transfer_plan([0, 1], 1e-4, 3e-4, sweep_lrs=[3e-5], subsets=[300])
    groups = {
        "finetune": {0: _res(0.020), 1: _res(0.022)},
        "scratch": {0: _res(0.030), 1: _res(0.034)},
        "finetune-n300": {0: _res(0.024)},
        "scratch-n300": {0: _res(0.060)},  # seed 1 not evaluated: no row
        "finetune-lr3e-05": {0: _res(0.025)},
    }
    times = {
        f"{r['group']}/seed{r['seed']}": {"wall_s": 10.0 + i, "cpu_s": 20.0, "epochs": 2} for i, r in enumerate(runs)
    }
    del times["scratch/seed1"]  # trained by an earlier invocation without a record: blank, not invented
    rows = ex.transfer_rows(
        REPO_MODEL, "dense-fourier-vel", {"train": 900, "val": 100}, {2: _res(0.040, 3)}, groups, runs, times
    )
    return rows


def test_rows_summary_and_csv(tmp_path):
    rows = _rows()
    assert [r["label"] for r in rows] == [
        "zero-shot",
        "fine-tuned",
        "scratch",
        "fine-tuned",
        "scratch",
        "fine-tuned (300 windows)",
        "scratch (300 windows)",
        "fine-tuned lr=3e-05",
    ]
    assert [r["train_windows"] for r in rows] == [0, 900, 900, 900, 900, 300, 300, 900]
    zero = rows[0]
    assert (
        zero["epochs"] == 0 and zero["train_windows"] == 0 and zero["val_windows"] == 100 and zero["init"] == REPO_MODEL
    )
    assert rows[2]["init"] == "scratch" and rows[4]["wall_s"] == ""
    summary = {s["label"]: s for s in ex.transfer_summary(rows)}
    assert summary["fine-tuned"]["val_mean"] == pytest.approx(0.021)
    assert summary["fine-tuned"]["val_std"] == pytest.approx(0.0014142136, rel=1e-6)  # sample std of two
    assert summary["scratch"]["n"] == 2 and summary["scratch"]["wall_s"] == pytest.approx(11.0)  # the one recorded
    ex.write_transfer_csv(tmp_path / "r" / "transfer.csv", rows)
    with open(tmp_path / "r" / "transfer.csv") as f:
        got = list(csv.DictReader(f))
    assert tuple(got[0]) == ex.TRANSFER_CSV_COLUMNS
    assert list(ex.TRANSFER_CSV_COLUMNS[:7]) == [
        "model",
        "init",
        "epochs",
        "train_windows",
        "val_windows",
        "val_mse",
        "wall_s",
    ]
    assert got[1]["val_mse"] == "0.020000" and got[1]["lr"] == "0.0001" and got[4]["wall_s"] == ""


def test_block_states_the_comparison_and_doc_keeps_hand_written_text(tmp_path):
    rows = _rows()
    info = {
        "counts": {"train": 900, "val": 100},
        "constant_val_mse": 0.05,
        "stats": {"method": "percentile", "min": 0.0, "max": 3.0},
        "init_stats": {"method": "percentile", "min": 0.01, "max": 28.0},
        "bags": ["a", "b"],
        "bag_seeds": [101, 102],
        "duration": 300.0,
        "machine": {"cpu": "x", "cores": 2, "os": "l", "python": "3", "torch": "2", "loadavg": [1, 1, 1]},
        "load_start": [1, 1, 1],
        "threads": 2,
        "stages": {"record": {"seconds": 5.0, "cpu_seconds": 4.0}},
        "commands": ["hdif dataset a b"],
        "published": {"dest": "d", "seed": 0, "val_mse": 0.02},
    }
    block = ex.transfer_block(ex.transfer_summary(rows), rows, info)
    # zero-shot 4.0, fine-tuned 2.1, scratch 3.2 (x 1e-2)
    assert "| zero-shot | none (zero-shot) | 0 | — | 4.00 |" in block
    assert "| fine-tuned | fine-tuned from `models/dense_sim_atv` | 2 | 0.0001 | 2.10 ± 0.14 |" in block
    assert "by -48 % against the ATV model zero-shot" in block
    assert (
        "On 900 train windows, 2 epochs each: fine-tuned 2.10 vs scratch 3.20 ×10⁻², the fine-tuned model's val MSE 34 % lower."
        in block
    )
    assert "On 300 train windows, 2 epochs each: fine-tuned 2.40 vs scratch 6.00" in block and "60 % lower" in block
    assert "9.5k" in block and "hdif dataset a b" in block
    doc = tmp_path / "transfer.md"
    ex.write_marked_doc(doc, block, "Transfer")
    doc.write_text(doc.read_text() + "\nHand-written discussion.\n")
    ex.write_marked_doc(doc, block.replace("4.00", "9.99"), "Transfer")
    text = doc.read_text()
    assert text.count(ex.TRANSFER_BEGIN) == 1 and "9.99" in text and "4.00 |" not in text.split("Per run")[0]
    assert text.rstrip().endswith("Hand-written discussion.")
    doc.write_text(ex.TRANSFER_END + "\n" + ex.TRANSFER_BEGIN + "\n")
    with pytest.raises(ex.ExperimentError, match="malformed transfer markers"):
        ex.write_marked_doc(doc, block, "Transfer")


def test_dispatch_dry_run_and_errors(tmp_path, capsys):
    assert (
        ex.main(["transfer", "--dry-run", "--out", str(tmp_path / "t"), "--seeds", "0", "--lr-sweep", "--subsets"]) == 0
    )
    out = capsys.readouterr().out
    assert "--robot warthog" in out and "--profile sim_warthog" in out and "dataset-train1000" not in out
    assert f"--init-from {REPO_MODEL}" in out and "configs/scratch-model.yaml" in out
    assert out.count("hdif train ") == 2 and out.count("hdif eval ") == 3  # --subsets given nothing: none
    assert ex.main(["transfer", "--dry-run", "--out", str(tmp_path / "t"), "--seeds", "0"]) == 0
    out = capsys.readouterr().out  # the defaults: a 1000-window subset pair, no lr sweep
    assert out.count("hdif train ") == 4 and "dataset-train1000 --out" in out and "--lr 3e-05" not in out
    assert ex.main(["transfer", "--init", str(tmp_path / "missing"), "--out", str(tmp_path / "t2")]) == 2
    assert "--init" in capsys.readouterr().err
    assert ex.main(["transfer", "--epochs", "0", "--out", str(tmp_path / "t3")]) == 2
    assert ex.main(["transfer", "--finetune-lr", "-1", "--out", str(tmp_path / "t3")]) == 2
    # The learning experiment still goes through its own parser.
    assert ex.main(["learning", "--dry-run", "--quick", "--out", str(tmp_path / "l")]) == 0
    assert "hdif record-sim" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        ex.main(["nonsense"])
