"""The options of a training run (:class:`Args`, the flags of ``python -m train.mappo``) and
how a saved run's options are read back, shared by the trainer and the trained policy."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from sacrifice_env.config import steps_for

from . import files

OBS_SCALES = ("count", "log1p")
CRITIC_INPUTS = ("mean", "concat", "agent")
SELECTIONS = ("last", "best")
SELECT_BY = ("mean", "worst")
LR_SCHEDULES = ("constant", "linear")
ADVANTAGE_NORMS = ("batch", "swarm")


@dataclass
class Args:
    preset: str = "meanfield"
    """config preset of the training env"""
    set: list[str] = field(default_factory=list)
    """config overrides FIELD=VALUE (repeatable)"""
    train_set: list[str] = field(default_factory=list)
    """overrides FIELD=VALUE of the training env only, on top of --set (repeatable): e.g.
    initial_state=random for a random start at every reset, r_int_range=(0.01,100) for a
    random r_int per swarm; the policy is still evaluated on the --set config"""
    mappo: bool = True
    """centralised critic (MAPPO); --no-mappo gives IPPO"""
    seed: int = 0
    """seed of the env, the networks and the sampling"""
    num_envs: int = 32
    """swarms simulated in parallel (the env's batch)"""
    train_T: float = 0.0
    """episode length T of the training env (0: the config's T); the actor never sees the
    time, so a policy trained on short episodes acts the same in long ones"""
    total_iters: int = 40
    """training iterations, each one episode of every swarm"""
    epochs: int = 4
    """PPO epochs over each batch"""
    minibatch: int = 4096
    """frames (swarm-steps) per minibatch"""
    lr: float = 1e-3
    """Adam learning rate"""
    lr_schedule: str = "constant"
    """the learning rate over the run: "constant" --lr throughout, "linear" from --lr at the
    first iteration down to --lr / total_iters at the last (torch's LinearLR, stepped once
    an iteration), so that the last actor is one the updates have settled on rather than a
    point of an oscillation"""
    gamma: float = 0.999
    """discount per step"""
    lmbda: float = 0.99
    """GAE lambda"""
    clip: float = 0.5
    """PPO clip epsilon (wide: the switching probabilities must move by orders of
    magnitude, and a ratio clipped at 1.2 lets a rare action grow only 20% per epoch)"""
    entropy: float = 0.001
    """entropy bonus coefficient"""
    advantage_norm: str = "batch"
    """how the GAE advantages are standardised before the PPO update: "batch" over the
    whole batch (every swarm, step and robot together, TorchRL's normalize_advantage),
    "swarm" within each swarm's episode, so that a swarm whose choices change its return
    little (a low r_int under --train-set r_int_range) weighs as much in the gradient as one
    where they change it a lot"""
    reward_scale: str = "none"
    """the training env's reward: "none" the team productivity as the env gives it,
    "optimum" each swarm's reward divided by the analytic optimum at its own r_int
    (SacrificeEnv's reward_scale), so that its return is its fraction of the optimum and,
    under --train-set r_int_range, a shortfall of 10% weighs as much at a low r_int as at
    a high one; well-mixed presets only. The log's productivity columns are then fractions
    of the optimum"""
    actor_drop: list[str] = field(default_factory=list)
    """observation columns the actor does not read, by name (repeatable; the time is never
    read): e.g. rate_all, so that on a config with tau_memory the actor reads r_int only
    from its memory of all meetings, as baselines.RegimeSwitching does. The critic reads
    every column"""
    hidden: int = 64
    """units in each of the two hidden layers"""
    critic_input: str = "mean"
    """what MAPPO's centralised critic reads: "mean" the swarm's mean observation (the
    fractions of robots in each mode, the mean rates: the counts the team's value depends
    on, whatever the robots' order), "concat" every robot's observation side by side;
    both give every robot one value, which suits the team reward. "agent" the robot's own
    observation beside the swarm's mean (MAPPO's agent-specific global state), one value
    per robot, which individual rewards need. IPPO's critic reads the robot's own
    observation whatever this says"""
    switch_prior: float = 0.01
    """probability of switching per step of the untrained actor (its output bias)"""
    obs_scale: str = "count"
    """how the windowed rates enter the networks: "count" log1p(rate * tau_window), the
    log of the window's count; "log1p" log1p(rate), which is about the rate itself (the
    rates are 0.0003-0.1/s in meanfield, so nearly invisible)"""
    action_mask: bool = True
    """train on the env's action mask (TorchRL's MaskedCategorical): a robot in PL_dagger,
    whose action the env ignores, has the one action "keep" with probability 1, so its
    sample adds nothing to the policy gradient instead of the team's advantage as noise.
    The trained actor acts the same either way (the ignored actions change nothing)"""
    decision_every: float = 0.0
    """seconds between the robots' decisions (0: every step): the env steps that many
    seconds per action, a switch acting at once and the modes kept in between, and the
    trained policy acts on the same grid when evaluated (on a config of another tau_p, on
    one of the same length in units of tau_p: train.policy.LearnedPolicy)"""
    eval_every: int = 0
    """evaluate the policy with the shared harness every this many iterations (0: never)"""
    eval_runs: int = 64
    """swarms per periodic evaluation (full-length episodes of the config)"""
    eval_r_int: list[float] = field(default_factory=list)
    """interaction rates at which each periodic evaluation also runs (the config with r_int
    replaced; well-mixed presets only): its score is then the mean over them of the steady
    productivity as a fraction of the analytic optimum, and --select best picks by that
    score, for a policy trained over a range of r_int (--train-set r_int_range)"""
    select: str = "last"
    """which actor becomes policy.pt: "last" the final one, "best" the one whose periodic
    evaluation (--eval-every, on its own seeds) was highest, for runs that peak and then
    drift; the log marks the chosen iteration"""
    select_runs: int = 0
    """with --select best, score each periodic evaluation's actor again on this many swarms,
    all on one seed of their own (common random numbers, so that iterations differ by their
    actors and not by their draws), and pick by that score instead of the evaluation's
    (0: by the evaluation's). The log keeps both"""
    select_by: str = "mean"
    """with --eval-r-int, what --select best compares over those rates: "mean" their mean
    fraction of the optimum (the log's eval_score), "worst" the lowest (eval_worst), for a
    policy whose target is a floor at every rate. --select best never picks an actor of
    the --critic-warmup iterations, which is the one the run started from"""
    imitate: str = ""
    """start the actor from a hand-designed rule instead of from --switch-prior: the
    literal of a dict {"pools": {r_int: (switch_rate, dr_below, pl_below), ...},
    "crossover": r} (and optionally "estimate": "window", the rule on the paper's
    columns alone) naming a baselines.RegimeSwitching, which the untrained actor is fit
    to by behaviour cloning on the rule's own episodes of the training env before the
    first iteration (train/imitate.py). "" (default): no such start"""
    imitate_epochs: int = 15
    """with --imitate, passes of the fit over the rule's episodes"""
    critic_warmup: int = 0
    """iterations at the start of the run that train the critic alone, the actor as it
    starts (with --imitate, so that the first updates of the cloned actor are made with a
    critic of its values rather than an untrained one)"""
    tensorboard: bool = False
    """also log every row to TensorBoard, under out/tb"""
    checkpoint_every: int = 5
    """write a checkpoint every this many iterations (and at the end)"""
    out: str = "runs/mappo"
    """folder for checkpoints, the CSV log and the trained policy"""
    resume: bool = False
    """continue from out/checkpoint.pt"""


def _field_docs() -> dict[str, str]:
    """The string literal under each Args field, for --help."""
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(Args))
    docs, body = {}, tree.body[0].body
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr):
            docs[node.target.id] = nxt.value.value
    return docs


Args.__doc_fields__ = _field_docs()


def decision_steps(args: Args, dt: float) -> int:
    """Core steps per decision."""
    return max(1, steps_for(args.decision_every, dt)) if args.decision_every else 1


# the values of options that older files do not record: what training did before they existed
LEGACY_ARGS = {"obs_scale": "log1p", "train_set": [], "critic_input": "concat",
               "action_mask": False, "select": "last", "advantage_norm": "batch",
               "reward_scale": "none", "lr_schedule": "constant",
               "actor_drop": [], "imitate": "", "imitate_epochs": 15, "critic_warmup": 0,
               "select_by": "mean"}


def saved_args(saved: dict, path) -> Args:
    """The training arguments a policy or checkpoint file records, older files' missing
    options filled with what training did before they existed."""
    unknown = sorted(set(saved) - {f.name for f in dataclasses.fields(Args)})
    if unknown:
        raise files.FileFormatError(f"file {str(path)!r} records training options this "
                                    f"version does not know: {', '.join(unknown)}")
    return Args(**{**LEGACY_ARGS, **saved})
