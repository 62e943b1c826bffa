"""`softbot sweep --dry-run`: every expanded run's settings validated as its worker would
validate them (the experiment file with the run's overrides, the plant's rig settings, the
trajectory and laps), so a value that every run would reject fails the dry run, naming the run,
its parameters and the key."""

from __future__ import annotations

from collections.abc import Sequence

from softbot_cli.campaigns.sweep_runs import RunSpec
from softbot_cli.config import from_dict
from softbot_cli.errors import UserError


def check_runs(specs: Sequence[RunSpec], source: str) -> None:
    """UserError for the first run of `specs` whose settings are refused."""
    from softbot_cli.experiment.protocol import count_steps, experiment_from_dict
    from softbot_cli.plants.simulated import VirtualRigConfig

    for spec in specs:
        params = ", ".join(f"{k}={v!r}" for k, v in spec.params.items())
        where = f"{source}: {spec.id}" + (f" ({params})" if params else "")
        experiment = spec.experiment
        if spec.robot is not None:  # a design point, checked by expand; its file is written when it runs
            experiment = {k: v for k, v in experiment.items() if k != "robot"}
        exp = experiment_from_dict(experiment, where)
        from_dict(VirtualRigConfig, spec.plant, where, prefix="plant")
        try:
            count_steps(exp, spec.trajectory, spec.laps)
        except UserError as e:
            raise UserError(f"{where}: {e}") from None
