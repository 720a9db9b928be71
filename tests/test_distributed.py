"""Data-parallel training (issue: torchrun), checked against one process: with global balance
statistics, R ranks each holding a shard take exactly the step one process takes on the whole
batch (the balance loss of section "Mixture of Horizons", Eq. 14-16, sees the global batch)."""

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from experiment import distributed
import experts
import toy_env
import train_toy as tt
from experiment import training
from experiment.data import build_dataset
from policy import MoHPolicy, PolicyConfig


def setup():
    cfg = tt.Config(out="unused", ckpt_dir="unused", batch_size=8, train_steps=1, warmup_steps=1, lr=1e-3)
    demos = experts.collect_demos("reach", 2) + experts.collect_demos("push-park", 2)
    obs, chunks = build_dataset(demos, 6)
    pcfg = PolicyConfig(obs_dim=toy_env.OBS_DIM, act_dim=toy_env.ACT_DIM, horizons=(2, 4, 6), width=16,
                        depth=1, heads=2, gate_noise=False, lambda_bal=1.0)  # a visible L_bal gradient
    return cfg, pcfg, obs, chunks


def rank_main(rank, world_size, init_file, out_file, balance_stats):
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world_size)
    cfg, pcfg, obs, chunks = setup()
    cfg.balance_stats = balance_stats
    world = distributed.World(rank=rank, size=world_size)
    policy = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="ddp", world=world)
    if rank == 0:
        torch.save(policy.state_dict(), out_file)
    distributed.close(world)


def ddp_step(tmp_path, balance_stats):
    out = tmp_path / f"{balance_stats}.pt"
    mp.spawn(rank_main, args=(2, str(tmp_path / f"rdzv-{balance_stats}"), str(out), balance_stats), nprocs=2)
    return torch.load(out, weights_only=True)


def test_two_ranks_with_global_balance_stats_take_the_single_process_step(tmp_path):
    cfg, pcfg, obs, chunks = setup()
    torch.manual_seed(0)
    start = MoHPolicy(pcfg).state_dict()
    single = training.train_policy(pcfg, obs, chunks, cfg, seed=0, name="single").state_dict()
    ddp = ddp_step(tmp_path, "global")
    moved = max((single[k] - start[k]).abs().max().item() for k in single)
    assert moved > 1e-4, "the step must move the parameters for the comparison to mean anything"
    for k in single:
        torch.testing.assert_close(ddp[k], single[k], atol=1e-5, rtol=0, msg=k)
