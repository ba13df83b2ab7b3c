"""DDP: two CPU processes under torchrun (gloo) match one process at the same global batch.

Batch norm is synchronised across ranks (CrossRankBatchNorm2d), augmentation is off and both runs
shuffle with the same seeded sampler, so each step sees the same global batch; only the order of
floating point reductions differs. The gradients of one step agree to ~1e-6 relative (checked
directly below); over several Adam steps that rounding noise grows a little (Adam divides by
sqrt(v), which magnifies noise in near-zero gradients), hence the looser end-to-end tolerance.
"""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from hdif.learning import checkpoint as ckpt
from hdif.learning import shards, train

SRC = str(Path(__file__).resolve().parents[2] / "src")


def make_data(root):
    g = torch.Generator().manual_seed(0)
    n_train, n_val, hw = 64, 24, 32
    rough = torch.rand(n_train + n_val, generator=g)
    p = torch.rand(n_train + n_val, 8, hw, hw, generator=g) * 0.2
    p[:, 0:3] += (0.6 - 0.4 * rough).view(-1, 1, 1, 1)
    p[:, 3:7] = torch.randn(n_train + n_val, 4, hw, hw, generator=g) * rough.view(-1, 1, 1, 1) * 0.3
    p[:, 7] = 0
    speed = torch.rand(n_train + n_val, generator=g) * 8
    cost = (0.6 * rough + 0.04 * speed).clamp(0, 1)
    with shards.ShardWriter(root, shard_size=40) as w:
        w.add("train", p[:n_train], cost[:n_train], speed[:n_train])
        w.add("val", p[n_train:], cost[n_train:], speed[n_train:])


def torchrun(argv):
    env = dict(
        os.environ,
        PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""),
        OMP_NUM_THREADS="1",
        PYTHONWARNINGS="ignore::FutureWarning",
    )
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(k, None)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", *argv]
    # Own session, so that on a timeout the workers die with the launcher instead of lingering.
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        # A hang guard, not a speed check: gloo ranks spin while waiting, so on a 2-core machine that
        # is busy with other work this 13 s run has taken over 240 s.
        out, err = proc.communicate(timeout=900)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise
    assert proc.returncode == 0, err[-3000:]
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def args(data, out, cfg):
    return [
        "--data",
        str(data),
        "--out",
        str(out),
        "--config",
        str(cfg),
        "--model",
        "dense-fourier-vel",
        "--epochs",
        "2",
        "--batch-size",
        "16",
        "--no-augment",
        "--amp",
        "off",
        "--threads",
        "1",
        "--no-progress",
        "--device",
        "cpu",
    ]


GRAD_CHECK = """
import copy, json, sys
import torch, torch.nn.functional as F
from hdif import features as feat, models
from hdif.learning import train
ctx = train.DistContext("cpu")
torch.manual_seed(0)
cfg = {"type": "dense-fourier-vel", "embed": 32, "mlp_hidden": 32, "patch_pixels": 32, "downsample": 2,
       "trunk_channels": [8, 16, 16, 32], "trunk_features": 32}
model = models.build_model(cfg)
reference = copy.deepcopy(model)  # plain BatchNorm2d, one process, the whole global batch
g = torch.Generator().manual_seed(1)
x = feat.normalize_patches(torch.rand(16, 8, 32, 32, generator=g))
s, c = torch.rand(16, generator=g) * 8, torch.rand(16, generator=g)
net = torch.nn.parallel.DistributedDataParallel(train.convert_cross_rank_batchnorm(model, ctx.bn_group))
mine = torch.arange(ctx.rank, 16, 2)  # this rank's half of the global batch
F.mse_loss(net(x[mine], s[mine]), c[mine]).backward()
if ctx.rank == 0:
    F.mse_loss(reference(x, s), c).backward()
    rel = {k: float((p.grad - q.grad).abs().max() / q.grad.abs().max())
           for (k, p), q in zip(model.named_parameters(), reference.parameters())}
    print(json.dumps({"grad_rel_err": rel}), flush=True)
# Train in the same process group: hdif.learning.train joins a group that already exists (and leaves it be);
# destroying and re-creating the default group inside one torchrun worker can hang on stale
# rendezvous keys.
rc = train.main(sys.argv[1:])
ctx.close()
sys.exit(rc)
"""


def test_two_gloo_ranks_match_one_process(tmp_path, capsys):
    make_data(tmp_path / "data")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        "model:\n  type: dense-fourier-vel\n  embed: 32\n  mlp_hidden: 32\n  patch_pixels: 32\n  downsample: 2\n"
        "  trunk_channels: [8, 16, 16, 32]\n  trunk_features: 32\nplot: false\n"
    )
    script = tmp_path / "ddp_run.py"
    script.write_text(GRAD_CHECK)
    # One launch does both: one step's gradients against one process, then `hdif train` itself.
    proc = torchrun([str(script), *args(tmp_path / "data", tmp_path / "ddp", cfg)])
    lines = [json.loads(l) for l in proc.stdout.strip().splitlines() if l.startswith("{")]
    rel = lines[0]["grad_rel_err"]
    assert len(rel) == 24  # every parameter tensor, batch-norm affine ones included
    assert max(rel.values()) < 1e-4, rel  # one step: same gradients up to rounding
    ddp_rows = lines[1:]

    assert train.main(args(tmp_path / "data", tmp_path / "single", cfg)) == 0
    single_rows = [json.loads(l) for l in capsys.readouterr().out.strip().splitlines() if l.startswith("{")]

    assert [r["epoch"] for r in ddp_rows] == [1, 2] == [r["epoch"] for r in single_rows]
    for d, s in zip(ddp_rows, single_rows):
        assert d["train_mse"] == pytest.approx(s["train_mse"], rel=2e-3)
        assert d["val_mse"] == pytest.approx(s["val_mse"], rel=2e-3)
    m_ddp, meta_ddp, _ = ckpt.load_checkpoint(tmp_path / "ddp" / "model")
    m_one, meta_one, _ = ckpt.load_checkpoint(tmp_path / "single" / "model")
    assert meta_ddp["training"]["world_size"] == 2 and meta_one["training"]["world_size"] == 1
    torch.manual_seed(0)  # train() seeds with config seed 0 before building: the initial weights
    fresh = train.models.build_model(meta_one["model"]).state_dict()
    for (k, a), b in zip(m_ddp.state_dict().items(), m_one.state_dict().values()):
        if k.endswith("num_batches_tracked") or k.endswith("fourier_B"):
            assert torch.equal(a, b), k  # counters and the fixed Fourier matrix
            continue
        moved = (b.float() - fresh[k].float()).norm()
        assert moved > 0, k  # training changed it, so agreement is not trivial
        # Within 10 % of how far training moved it (Adam-amplified rounding noise, see the docstring).
        assert (a.float() - b.float()).norm() < 0.1 * moved + 1e-6, k
