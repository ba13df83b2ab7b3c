"""`hdif experiment learning --dry-run` prints the commands the real run runs (the ResNets' train
subset included), and the full protocol publishes the shipped model."""

import json

from hdif.experiments import learning as ex


def _train_lines(out: str) -> dict:
    lines = {}
    for ln in out.splitlines():
        if "$ hdif train " in ln:
            model = ln.split("--model ")[1].split()[0]
            data = ln.split("--data ")[1].split()[0]
            lines.setdefault(model, set()).add(data)
    return lines


def test_dry_run_trains_the_resnets_on_the_subset_as_the_real_run_does(tmp_path, capsys):
    out = tmp_path / "l"
    assert ex.main(["learning", "--dry-run", "--out", str(out), "--seeds", "0"]) == 0
    text = capsys.readouterr().out
    lines = _train_lines(text)
    subset, full = str(out / "dataset-train8000"), str(out / "dataset")
    for t in ("patch", "patch-vel", "patch-fourier-vel"):
        assert lines[t] == {subset}, (t, lines[t])
    for t in ("random", "sigma-z-v", "sigma-z-rgb-v", "dense-fourier-vel"):
        assert lines[t] == {full}, (t, lines[t])
    assert "ResNet training subset" in text
    assert f"-> {ex.SHIPPED_DENSE}" in text  # the full protocol publishes the shipped model


def test_dry_run_with_a_small_data_set_trains_on_all_of_it(tmp_path, capsys):
    out = tmp_path / "l"
    (out / "dataset").mkdir(parents=True)
    (out / "dataset" / "manifest.json").write_text(json.dumps({"counts": {"train": 5000, "val": 900}}))
    assert ex.main(["learning", "--dry-run", "--out", str(out), "--seeds", "0", "--skip-record"]) == 0
    lines = _train_lines(capsys.readouterr().out)
    assert lines["patch"] == {str(out / "dataset")}  # 8000 >= 5000 train samples: no subset, as in the real run


def test_quick_never_publishes_over_the_shipped_model(tmp_path, capsys):
    assert ex.main(["learning", "--dry-run", "--quick", "--out", str(tmp_path / "q")]) == 0
    text = capsys.readouterr().out
    assert f"-> {tmp_path / 'q' / 'models' / 'dense_sim'}" in text and ex.SHIPPED_DENSE not in text
