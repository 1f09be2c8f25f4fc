import pytest

from holodex_cli.ablation import SweepConfig, run_sweep
from tests.synthetic import make_dataset


def tiny_config(**changes) -> SweepConfig:
    """The smallest sweep that still has every kind of cell: 1 algo, 3 policies, 2 sizes, 2 seeds."""
    base = dict(algos=["byol"], policies=["vinn", "bc", "bc-rep"], demos=[1, "all"], seeds=2,
                k=[1, 3], backbone="small", image_size=32, encoder_steps=3, encoder_batch_size=16,
                bc_steps=4, bc_batch_size=8, sim_episodes=0,
                method_options={"byol": {"proj_hidden_dim": 64, "pred_hidden_dim": 64}})
    base.update(changes)
    return SweepConfig(**base)


@pytest.fixture(scope="session")
def sweep_dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("ablation") / "ds"
    make_dataset(path, episodes=5, frames=12, size=32, state_dim=4, seed=1)
    return path


@pytest.fixture(scope="session")
def full_sweep(sweep_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweeps") / "full"
    summary = run_sweep(sweep_dataset, out, tiny_config())
    return out, summary
