"""Every number the learner uses, in one dataclass, and the presets: the paper's two and TD3's.

Defaults are the released code's (REFERENCE.md section 2) where it had one: gamma 0.90,
tau 0.01, batch 512, buffer 1e6, one gradient step every 5 environment steps, PER alpha 0.3,
lambda 0.2, eps 0.2, eps_D 0.4. A preset is a named set of overrides and nothing else, so
every preset runs exactly the same code: as in stable-baselines3, DDPG is TD3 with TD3's three
switches (``twin_critics``, ``target_noise``, ``policy_delay``) off.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any


class LearnerConfigError(ValueError):
    """A configuration value is out of range, of the wrong type, or unknown."""


NOISE_KINDS = ("gaussian", "ou")
PRECISIONS = ("float32", "bfloat16")
DEVICES = ("auto", "cpu", "cuda")
HEADING_INPUTS = ("angle", "sincos")
PRETRAIN_MODES = ("td", "clone", "guide")


@dataclass(frozen=True)
class LearnerConfig:
    # networks and optimisation
    hidden: int = 500
    """Width of each of the three dense layers in actor and critic (paper: 500)."""
    actor_lr: float = 1e-4
    """Adam learning rate of the actor (paper: 1e-4)."""
    critic_lr: float = 1e-4
    """Adam learning rate of the critic (paper: 1e-4)."""
    gamma: float = 0.90
    """Discount factor (released code: 0.90). Its horizon is about 1 / (1 - gamma) steps: 10
    at 0.9, 0.26 m of driving, too short to see that turning toward a goal beside or behind
    the robot pays (docs/results/README.md, session 13); ``td3fd-crowd`` uses 0.98."""
    crash_bootstrap_penalty: float = 0.0
    """Bootstrap a collision as if the crashed robot went on paying this penalty every step:
    a collision's TD target gains ``gamma * p / (1 - gamma)`` (a terminal step with a
    negative reward is a collision; an arrival's is positive). Why: with the paper's reward
    (-100 a step within 0.5 m of an obstacle, -200 once for the collision that ends the
    episode) and gamma 0.9, four steps in that zone are worth less than the crash even with
    the best future after them (-100 x 3.44 + 0.66 x 109 = -272 < -200), so the critic values
    driving into an obstacle above a slow escape; at -100 (the proximity penalty) a crash
    costs as much as staying in the zone for good (its target -200 + 0.9 x -1,000 = -1,100).
    Stored and reported rewards stay the paper's; 0 is the paper's method."""
    n_step: int = 1
    """Rewards in each TD target before it bootstraps (``app.learner.replay``): with n > 1 a
    row's target is ``sum_k gamma^k r_{t+k} + gamma^n Q'(s_{t+n})`` over its episode's next
    n steps (fewer where it ends), as DDPGfD and D4PG use. Why: the proximity penalties and
    the collision reach the states up to n steps before a crash in one update, rather than
    through n bootstraps of a critic that does not know them yet, which is how a young critic
    comes to rate speed near obstacles above turning away. Older steps were driven by an
    older policy, so the sum is biased off-policy: keep n small. 1 is the paper's method.
    Not with ``crash_bootstrap_penalty`` (its collision test reads a one-step reward).
    Measured at 5 (session 10, docs/results/README.md): the corridor's served actors arrived
    57-95 times in 100 against 20-72 without it (5 seeds, not distinguishable); in the
    cluttered world 4 of 5 seeds met the issue-13 target and one never arrived."""
    n_step_demos_only: bool = False
    """With ``n_step`` > 1, sum only demonstration rows; the agent's own rows keep one-step
    targets. Why: the seed that never arrived with ``n_step=5`` (session 10) had a critic loss
    on its own rows of 1,600-4,200 against 94-205 without n-step, and a mean Q of -57 against
    -11. Its own early steps are exploration (noise, a young actor), so their sums are the
    off-policy and high-variance ones, while a demonstration's sum is what the demonstrator's
    policy earned, the value DDPGfD's n-step loss is there to propagate. Measured (session 11,
    docs/results/README.md): cluttered 91/0, 97/0, 97/0, 84/16 arrivals/collisions in 100
    against 89/2, 83/2, 98/1, 95/3 with all rows summed (4 seeds, not distinguishable); its
    own-row loss was 59-315 against 314-4,331. Corridor seed 0: 19/27 against 88/2, so the
    corridor's gain from n-step needs the own rows summed."""
    critic_huber_delta: float = 0.0
    """Above this TD error the critic's loss grows linearly rather than squared (Huber, as
    DQN clips its error), scaled so that below it the gradient is the squared error's: each
    row's error counts at most ``delta``. Why: with ``n_step=5`` the critic's loss on own rows
    ran at 1,600-7,100 in the first 10,000 steps (sums of -100 proximity penalties and a -200
    crash) against 50-300 without it, so a few rows' errors of hundreds set the critic's step.
    The dashboard's ``critic_loss`` stays the squared error. 0 is the paper's squared error.
    Measured at 20 with ``n_step=5`` (session 11, corridor, 2 seeds, docs/results/README.md):
    86/14 and 87/10 arrivals/collisions in 100 against 88/2 and 9/10 without it: not a fix."""
    reward_scale: float = 1.0
    """Factor on every reward in the TD target, for the reward-scale ablation. The pool keeps
    the unscaled rewards and the reported step rewards are unscaled; Q values (and the mean Q
    metric) are in scaled units."""
    tau: float = 0.01
    """Soft target update rate (released code: 0.01)."""
    actor_average_tau: float = 0.0
    """Rate of a running average of the actor's weights (Polyak averaging of the policy; SWA
    for deep RL, Nikishin et al. 2018, "Improving stability in deep reinforcement learning with
    weight averaging"), moved once per actor step as ``average <- average + max(rate, 1/k) x
    (actor - average)`` on the k-th step, so it starts as a plain mean of the steps so far. The
    checkpoints hold, and the evaluations drive, the average; self-play explores with the
    actor itself, so training is what it would be without it. Why: one gradient step moves the
    actor's answer near a wall, and a checkpoint is a snapshot taken wherever it was; an average
    over a window of steps is what the critic has been rating lately. 0.003 is a window of
    about 330 actor steps: 1,300 own steps at ``td3fd-crowd``'s 0.5 updates a step and delay
    2, half a checkpoint interval (the target actor's tau 0.01 is 400 own steps). 0 is off:
    the checkpoints hold the actor as it is. Measured at 0.003 in the corridor (session 29,
    seeds 0-3, each run against its own online actors, ``scripts/online-actors``): 3 of 4
    seeds on issue 13's target against 2, but 345 against 357 on (arrivals - 5 x collisions)
    in the final missions, the differences within the 20-mission draws; late in a run the two
    actors nearly coincide, early the average lags. So no preset has it."""
    batch_size: int = 512
    """Transitions per gradient step (released code: 512)."""
    updates_per_step: float = 0.2
    """Gradient steps per environment step (released code: one every 5 steps). ``td3fd-crowd``
    takes 0.5: at 0.2 two of its five cluttered seeds arrived in no more than 6 of 20
    evaluation missions before step 15,000; at 0.5 every seed arrived in 18-20 of 20 by step
    7,500, for 1.6-1.8 times the learner's time on a 2-core CPU (docs/results/README.md,
    session 25)."""
    learning_starts: int = 1000
    """Transitions the buffer must hold before the first gradient step."""
    warmup_self_play_steps: int = 0
    """Self-play steps before the first gradient step, however many demonstrations the buffer
    already holds. With demonstrations, ``learning_starts`` is met at step 0: the critic then
    learns from successful drives only, rates driving fast everywhere, and the actor copies
    the demonstrator's full speed before a single collision has been seen (the early dip in
    docs/results/). ddpg waits ``learning_starts`` own steps anyway; 0 keeps the paper's
    method."""
    update_precision: str = "float32"
    """Precision of the update's large (hidden x hidden) matrix products: 'float32', or
    'bfloat16' (both factors rounded to bfloat16, the product accumulated and returned in
    float32; Adam, the targets and the priorities stay float32). bfloat16 is several times
    faster on CPUs with AMX or AVX512-BF16 and slower on others (``navcoach bench learner``).
    It changes what is learnt, though: with ``td3fd-crowd`` (session 16, cluttered world,
    1,001 expert keyboard steps, seeds 0-1) its served actors scored 97/3 and 91/8
    (arrivals/collisions in 100) against float32's 96/0 and 100/0, in half the learner's
    wall-clock (225 s against 451 s); so no preset uses it."""
    critic_layer_norm: bool = False
    """LayerNorm on each of the critic's hidden layers, before its ReLU. Why: a critic
    trained beside demonstrations extrapolates to the actions they do not hold, and the
    actor climbs that error (this project's runs: Q of the actor's action on demonstrated
    states above the demonstrated action's, then collisions); normalised features bound how
    far Q can grow away from the data (Ball et al. 2023, RLPD, which mixes offline and online
    data as DDPGfD does). The update then takes the autograd path (``fast_path`` does not
    cover it). Off is the paper's critic."""
    actor_previous_action: bool = True
    """Whether the actor sees the previous step's action (observation entries ``prev_v``,
    ``prev_w``); the critic always does. Off, the actor takes them as 0 (zeroed inside the
    network, so the stored layout and every saved model keep their 28 entries). Why: with the
    action-rate term (``actor_rate_weight``) the cheapest way to keep ``|pi(s) - a_prev|``
    small is to copy ``prev_w`` from the input, and a copied turn circles. Session 18, corridor,
    3,006 expert keyboard steps, ``scripts/timeouts`` (its ``w_copy``, the slope of the turn in
    ``prev_w``) on the 20 evaluation missions of the served actors: 0.82 for ``td3fd-crowd``
    seed 1, which timed out in all 20 (its checkpoint at step 15,000 circled on the spot),
    0.54-0.55 for seed 0, which arrived in 18, and -0.20 to 0.24 for ddpg seed 0. The keyboard's shimmy is the same input read the other way (turn = -prev_w, session
    15). Measured against ``td3fd-crowd`` at seeds 0-2 (session 18, docs/results/README.md): it
    won 2 of 3 cluttered seeds and 1 of 3 corridor seeds (where its actors still drove up the
    dead-end branch and past goals), so no preset has it. On is the paper's actor."""
    heading_input: str = "angle"
    """How the networks see the goal's heading (observation entry 25, the angle / pi):
    'angle' takes it as it is; 'sincos' replaces it with sin and cos of the angle (29 inputs,
    computed inside the networks, so the stored observation layout, the pool and every saved
    model stay as they are). Why: the angle jumps from +1 to -1 as the goal passes behind
    the robot, so two states a degree apart are as far apart as the network's inputs get, and
    a goal behind the robot is learnt twice, once per sign; sin and cos are continuous there
    (session 13's corridor timeouts include starts facing away from the goal that drove up
    the dead-end branch). Measured in session 14 (docs/results/README.md, 3 seeds a world):
    in the corridor its served actors timed out in 0-1 of 20 missions against the angle's
    2-12 but collided 4-7 times in 100 against 0-3; in the cluttered world it won 1 seed of
    3; so ``td3fd-crowd`` keeps the angle. 'angle' is the paper's input."""
    hindsight_goals: int = 0
    """Relabelled copies of each self-play episode added to the buffer, each with the goal
    moved to where the robot was after a random step of it (HER's "future" goals,
    :mod:`app.learner.hindsight`), each starting at the world's shortest mission distance from
    its goal or farther; 0 adds none. Why: the corridor's served actors steer by the
    walls more than by the goal (session 18: goals passed at 0.7-1.4 m, starts facing away
    from the goal driving up the dead-end branch), and an episode that missed its goal still
    shows how to reach every place it passed. Demonstrations are relabelled only with
    ``hindsight_demos``. Measured in session 19 (docs/results/README.md) at 1-2 seeds a
    world only: with sin and cos, cluttered seed 0 served 100/0 in 100; without the minimum
    distance its copies rewarded circling (fixed). Session 20, 3 seeds a world with sin and
    cos and the blind actor: it won 1 seed of 3 in each world against ``td3fd-crowd``, with
    the best corridor run yet (99/0) and one of its worst (24/7, one loop along the walls
    whatever the goal); so no preset has it. Off is the paper's method."""
    hindsight_demos: bool = False
    """Relabel each finished demonstration episode too, ``hindsight_goals`` copies of it, from
    the poses and reward terms the game stored with its steps (episodes stored without them
    are left as they are). The copies are demonstrations: they get the demonstration bonus,
    they follow their episode's moderation and quality, and their samples count towards its
    player's credit. Why: a demonstration that timed out, or passed places on its way, shows
    a player's driving to each of them; the corridor's recordings of keyboard experts ended
    6 of 10 missions at the goal (session 18). Not measured yet."""
    device: str = "auto"
    """Torch device of the networks and the update: 'cpu', 'cuda', or 'auto' (CUDA where this
    machine has it, else the CPU). 'cuda' on a machine without CUDA is refused at start."""
    fast_path: bool = True
    """On the CPU, run the update through the hand-written passes of
    :mod:`app.learner.backprop` (faster: ``navcoach bench learner``) instead of autograd.
    Every other device, and ``False``, takes the autograd path; both compute the same step
    (``tests/learner/test_update_paths.py``)."""
    torch_threads: int = 1
    """Intra-op threads for torch; 0 leaves torch's default. One, because the learner shares
    the cores with its own simulation and the server: on a busy 2-core machine two threads
    made an update up to 7x slower (waiting on each other), not faster."""

    # TD3's three changes (Fujimoto et al. 2018), each a switch; all off is DDPG
    twin_critics: bool = False
    """Clipped double-Q: two critics, and the TD target takes the smaller of their target
    values, which counters the critic's overestimation that the actor otherwise exploits. The
    actor and the priorities follow the first critic."""
    target_noise: float = 0.0
    """Target policy smoothing: Gaussian noise of this scale on the target action (in units of
    half each action's range, TD3's "max action"; TD3's default 0.2), so that the target does
    not follow a narrow peak of Q. 0 is off."""
    target_noise_clip: float = 0.5
    """Bound of that noise, in the same units (TD3's default 0.5)."""
    policy_delay: int = 1
    """Critic steps per actor step; the target networks move with the actor (TD3: 2), so the
    actor follows a critic that has settled a little. 1 is DDPG."""

    # replay
    buffer_size: int = 1_000_000
    """Slots in the replay buffer, demonstrations included (released code: 1e6)."""
    per_alpha: float = 0.3
    """Priority exponent; 0 makes sampling uniform (the ddpg baseline)."""
    per_beta0: float = 0.4
    """Importance-weight exponent at the start, annealed linearly to 1."""
    per_beta_steps: int = 100_000
    """Environment steps over which beta reaches 1."""
    per_lambda: float = 0.2
    """Weight of |grad_a Q|^2 in the priority (released code: 0.2)."""
    per_eps: float = 0.2
    """Constant added to every priority (released code: 0.2)."""
    per_eps_demo: float = 0.4
    """Added to the priority of demonstration transitions only (released code: 0.4)."""
    demo_share_max: float = 1.0
    """The largest expected share of demonstrations in a sampled batch; where their priorities
    would give them more, each batch row draws from the demonstrations with this probability
    and from the agent's own steps otherwise (``ReplayBuffer``). 1 is the paper's method (no
    cap). Why a cap: demonstrations are permanent and a live service's grow without bound, so
    without one the agent's own steps (its own mistakes) become a vanishing share of what it
    learns from; with 30,000 demonstration steps they would be most of every batch for the
    whole of a 25,000-step run. Measured with ``td3fd-crowd`` (session 15,
    docs/results/README.md): in the corridor, with 30,007 expert keyboard steps of which half
    the missions timed out, 0.25 with ``heading_input=sincos`` served 19/0/1, 20/0/0 and
    17/0/3 (arrivals/collisions/timeouts of 20; 82/0, 98/0, 89/1 in 100), every seed at
    issue 13's corridor target, where session 14's uncapped runs collided 4-7 times in 100;
    in the cluttered world, with 30,011 steps of which 88% of missions arrived, 0.25 circled
    its goals on seed 0 (1/5 in 100) where the uncapped run arrived 97/2. So 1 stays. Session 37:
    uncapped, today's ``td3fd-crowd`` with 30,015 corridor steps (its quality minimum dropping
    26 of the 30 timed-out missions) served 20/0/0 on all 5 seeds, 95-99 of 100 final."""
    use_demos: bool = True
    """Load human and scripted transitions from the pool as permanent demonstrations."""
    demo_quality_min: float = 0.0
    """Demonstrations whose episode's quality score (``app.storage.quality``, in [0, 1]) is
    below this are not sampled, nor are those of an episode still open (no score yet); 0
    samples every one. Off (0) by default: with the default crowd mix at 3 seeds
    (docs/results/README.md), 0.5 kept 769 of 3,796 steps and two of its three served actors
    collided (5 and 24 in 100), where 0 gave three collision-free ones; with 30% griefers,
    0.5 kept 1,131 of 3,877 steps and one served actor never arrived (0 and 5 collisions in
    100), where 0 arrived 86-99 times; the threshold drops the crashes and slow drives the
    critic learns caution from. With a recording of 1,000 expert keyboard steps half of which
    was one 500-step timeout beside a wall (score 0; session 11, corridor, ``n_step=5``),
    0.05 gave 93/0, 58/3 and 26/6 against 88/2, 9/10 and 2/5 without it (3 seeds, not
    distinguishable; the demonstrations' share of the batches halved too). ``td3fd-crowd``
    uses 0.1, above the creeping drives of the default mix's novices (0.06-0.07, session 13)
    and below every expert keyboard episode of sessions 12-13 that 0.05 kept (0.11 and up).
    Excluded demonstrations (moderation) are never sampled, whatever this says."""
    demo_quality_bonus: bool = False
    """Scale each demonstration's priority bonus ``per_eps_demo`` by its episode's quality
    score, so a weak drive is replayed about as often as the agent's own steps and a clean
    arrival as in the paper (an episode without a score yet keeps the whole bonus). Off by
    default, the paper's constant bonus: with the default crowd mix at 3 seeds
    (docs/results/README.md, session 9) its served actors collided 7, 0 and 7 times in 100,
    where sampling every step unweighted gave 0, 1 and 0."""
    bc_weight: float = 0.0
    """Weight of a behaviour-cloning term ``|pi(s) - a|^2`` on demonstration rows in the
    actor's loss, in units of the batch's mean |Q(s, a)| so that it does not depend on the
    reward scale (TD3+BC's normalisation, where 0.4 corresponds to its alpha of 2.5). 0 is the
    paper's method, which has none."""
    bc_q_filter: bool = True
    """Clone a demonstration only where the critic rates its action above the actor's own
    (the Q-filter of Nair et al. 2018), so a bad demonstration is not imitated."""
    bc_decay_updates: int = 0
    """With ``bc_weight`` > 0, the cloning term's weight falls linearly from ``bc_weight`` at
    the first gradient step to 0 at this one, and stays 0 after it; 0 keeps it constant. Why:
    an actor cloned before self-play (``demo_pretrain_mode='clone'``) drives like the players
    but fell after its first updates (session 31), pulled by critics that had seen only 1,000
    own steps; the term holds it near the demonstrations while the critics learn, and leaves
    the actor to them once they know its actions' worth. Measured (session 32, cluttered,
    decaying from 0.4 over 5,000 updates): it delayed the fall, did not stop it; the cloned
    actor held ddpg's plateau while the term lasted and lost it as the term weakened (trailing
    reward 1.5 a step over own steps 10,000-15,000 on seed 0, 3.4-4.0 over 7,500-10,000 with
    an actor blind to the previous action), so it is in no preset."""
    clone_anchor_weight: float = 0.0
    """Weight of ``|pi(s) - pi_clone(s)|^2`` over every row of the batch in the actor's loss,
    ``pi_clone`` the actor as ``demo_pretrain_mode='clone'`` left it (a frozen copy), in units
    of the batch's mean |Q(s, a)| as ``bc_weight``; the term is off until a clone exists (no
    pre-training, too few demonstrations). Why: ``bc_weight`` pulls only on the demonstrated
    states, which are a few missions (session 34's 1,000 expert keyboard steps: 4). In that
    session's ``clonewarmhold`` seed 0 (ad hoc, ``docs/results``) the actor, held by
    ``bc_weight=0.4``, moved from its checkpoint at step 2,500 (the clone, still held by the
    critics' warm-up) to the one at 5,000 3.4 times as far on the run's own states as on the
    demonstrated ones (mean ``|pi_5000 - pi_2500|^2`` 0.160 against 0.047), while its trailing
    reward fell from 7.5 to 1.7 a step within 200 steps of the release: the clone drove well on
    missions the players never drove, and nothing held it there.
    The anchor keeps the cloned behaviour everywhere as the prior the critics move it from
    (a behaviour-regularised actor, as BRAC's, towards the pre-trained policy). Measured
    (session 35, cluttered, 5 seeds, 0.4 on session 33's ``clonehold``): it keeps the clone's
    mistakes too. The actor stayed within 0.010-0.036 of the clone on its own states, its
    served actors collided 7-9 times in 100 on 4 of 5 seeds (``clonehold``: 0-1 on all 5),
    and 2 seeds still fell below 0 a step after the first updates, so it is in no preset."""
    actor_preact_weight: float = 0.0
    """Weight of the actor's mean squared pre-activation ``|z|^2`` (its outputs before the
    sigmoid and tanh) in its loss, in units of the batch's mean |Q(s, a)| as ``bc_weight``. In
    every demonstration method half the actor's outputs sat at a bound from step ~500 on (the
    speed, copied from a demonstrator at full speed: docs/results/), where the sigmoid is flat
    and the actor can hardly learn to slow down near an obstacle; the term keeps ``z`` where
    the heads still have a slope. 0 is the paper's method, which has none."""
    actor_rate_weight: float = 0.0
    """Weight of an action-rate term ``|pi(s) - a_prev|^2`` in the actor's loss, ``a_prev``
    the action executed on the step before, which the observation carries (``prev_v``,
    ``prev_w``), in units of the batch's mean |Q(s, a)| as ``bc_weight``: CAPS's temporal
    smoothness (Mysore et al. 2021) without a second state. Why: keyboard players turn -1, 0
    or +1, and the crowd preset's actors learned from 1,000 expert keyboard steps to turn full
    left and full right on alternate steps (session 15, cluttered: 81-97% of steps reverse
    the turn, mean |dw| 1.47-1.76 rad/s a step, ddpg's 0.015-0.027), a shimmy a real robot
    would shake at and that slows its drive. At 0.05 (session 15, same pool, seeds 0-1) the
    served actors reversed their turn on 0-0.2% of steps (mean |dw| 0.03-0.04), arrived in
    253-288 steps on average where ``td3fd-crowd`` took 331-347, and arrived
    99/1 and 95/5 in 100 against 87/1 and 86/0. Session 16 (another recording of 1,001 steps,
    seeds 0-4): 99/0, 100/0, 98/2, 84/2, 99/0 against 96/0, 100/0, 95/3, 96/0, 97/3; the served
    actor met the cluttered target (19/20 with 0 collisions; 95/100 with at most 2) on 4 seeds
    of 5 against 3, which met the rule set down before those seeds finished. But in the
    corridor (session 16, a recording whose players arrived once in 4 missions) it lost both
    seeds run: 17/2 and 40/1 against 60/6 and 67/3 (its seed-0 actor drove at 0.6 of full
    speed and timed out in 15 of 20), so ``td3fd-crowd`` does not take it over both
    components: a preset that wins in one world and loses in the other would be tuned to the
    world. It takes it on the turn alone (``actor_rate_turn_only``, session 17). CAPS's
    spatial term (the action's change under noise on the observation) did not stop the
    shimmy: it is smooth in the observation (the next turn is minus the previous one), and
    at a weight of 0.1 the actor settled on turning on the spot. 0 is the paper's method,
    which has none."""
    actor_rate_turn_only: bool = False
    """Apply ``actor_rate_weight`` to the turn ``w`` alone, leaving the speed free. Why: the
    keyboard shimmy is in the turn (the speed keys do not alternate), and with both
    components held to the previous step's action the corridor's actors drove at 0.6 of full
    speed and timed out (session 16, seed 0: 15 of 20). Session 17 (1,001 expert keyboard
    steps, at 0.05): in the corridor it served 92/0, 73/0, 35/0 and 76/0 (arrivals/collisions
    in 100) against ``td3fd-crowd``'s 66/0, 64/1, 67/0 and 55/0, seed 0 arriving in all 20 of
    its evaluation missions, at 0.75-0.82 of full speed on its arrivals; in the cluttered
    world 97/1 and 99/1 against 85/0 and 96/4 (seeds 0-1), with a mean |dw| of 0.01-0.03
    against 0.23-1.73 at the last evaluation. So ``td3fd-crowd`` takes it. Off: the term
    covers both components, as session 16 measured it."""
    demo_pretrain_updates: int = 0
    """Gradient steps on the demonstrations alone before the first self-play step (DQfD's
    pre-training phase). 0 is the paper's method, which has none; they cost no environment
    steps, only wall-clock."""
    actor_warmup_updates: int = 0
    """Gradient steps that train the critics alone, the actor held where it is (the targets
    still move on TD3's schedule), from the first update on. Tried because an actor cloned
    from 1,002 expert keyboard steps (``demo_pretrain_mode='clone'``) fell after its first
    update (session 31, ``clone2k`` seed 0: 6.51 a step over own steps 1,000-2,000, 0.49 over
    3,000-5,000, ``scripts/run-metrics``), as if pulled by critics that did not yet know what
    its actions are worth. At 2,000 (``clonewarm``, seed 0) the fall came later and deeper:
    about 8 a step while held, then 0.93 over 7,500-10,000 and an evaluation of 0 arrivals at
    10,000, so no preset has it. 0 is the paper's method."""
    demo_pretrain_after_warmup: bool = False
    """Run the ``demo_pretrain_updates`` steps when the ``warmup_self_play_steps`` have ended,
    just before the first gradient step, instead of before the first self-play step. Why: an
    actor cloned first (``demo_pretrain_mode='clone'``) drives the warm-up like the players, so
    the critics' first batches hold nothing but good drives, and the clone fell after its first
    updates on 3 of 5 cluttered seeds (session 33, ``clonehold``); every remedy tried since
    kept the clone driving the warm-up (docs/results/README.md, sessions 31-35). After it, the
    warm-up is driven by the untrained actor, collisions included, as in the preset. The
    pre-training then samples the whole buffer (the clone's loss still counts demonstration
    rows only). Its steps are kept by the next checkpoint; a run stopped before that does
    them again when resumed. Measured (session 36, cluttered, 5 seeds, on ``clonehold``): the
    served actors arrived 92-97 times in 100 with 0-4 collisions, 1 seed of 5 on issue 13's
    target (``clonehold``, on another recording: 3), and one seed still fell below 0 a step
    after its first updates (another at 5,000-7,500), so it is in no preset. Off: before
    self-play, DQfD's order."""
    demo_pretrain_mode: str = "td"
    """What the ``demo_pretrain_updates`` steps train. 'td': ordinary gradient steps (critic and
    actor, with the preset's losses) on the demonstrations alone, as DQfD. 'clone': the actor
    alone learns the demonstrated actions (mean ``|pi(s) - a|^2`` over demonstration rows), the
    critic is left as it starts, and the target actor (and the averaged one) start at the
    cloned actor. Why clone: td pre-training on successful drives alone taught the critic to
    rate actions nobody took too well (docs/results/history, ``fd-bc-pre``: the earliest to
    ddpg's plateau and the least safe), while the preset's 1,000 warm-up steps are driven by an
    untrained actor at about -2.5 a step, which bounds its quick-mode steps ratio near 0.15
    (docs/results/README.md, session 30); cloned, the warm-up drives like the players. Session
    31 (cluttered, 2,000 clone steps, seeds 0-1): it reached ddpg's plateau at step 1,005, a
    ratio of 0.06, but fell after the first update and held the level only from 0.61 of
    ddpg's steps (the preset 0.35); its served actors 99/100 with 0 collisions, as the preset's.
    So no preset has it yet. 'guide': the same cloning trains a separate actor, the *guide*
    (blind to the previous action, as sessions 33-36's clones), which is then frozen and
    drives self-play, exploration noise and near starts included, until the actor's periodic
    evaluation scores at least the guide's on the same missions (the ranking rule's score;
    the guide is evaluated once, when cloned); each later evaluation decides again which of
    the two drives. The actor, its targets and its losses are the preset's and are never
    cloned, and checkpoints hold the actor, never the guide. Why: every clone above drove well
    from its first step and then fell, because the clone was the actor the critics' gradients
    moved (sessions 31-36); a frozen guide cannot fall, so the training curve starts at the
    players' level (jump-start RL, Uchendu et al. 2023), while the actor a user gets learns as
    the preset's does, from the guide's drives and the demonstrations. The training curve is
    then the driver's, guide or actor, which the metric ``guide_drives`` (1 while the guide
    drives, at each evaluation) tells apart. The risk is the actor's: it learns off-policy
    from another policy's drives until it drives itself (Fujimoto et al. 2019), and with the
    guide on every mission it did not learn (session 39; see ``guide_share``). Clone steps
    add nothing to the players' credit: they have no TD error to tally."""

    guide_share: float = 1.0
    """With ``demo_pretrain_mode='guide'``: while the guide drives, the share of self-play
    missions it drives (each mission drawn, seeded by the run seed and the mission number);
    the actor drives the others. Why: with 1 (the guide on every mission) the actor never
    drove and its evaluations had 0 arrivals at every step to 15,000 on 2 of 2 cluttered seeds
    (docs/results/README.md, session 39), as an actor that learns only from another policy's
    drives does (Fujimoto et al. 2019); below 1 it has drives of its own to learn from, and
    the guide's add good drives as a larger dose of demonstrations would. Once the actor
    scores as well as the guide, the actor drives every mission, whatever the share. Session
    39 (cluttered, 1,002 expert keyboard steps, seeds 0-1, 0.5): the actor took over at the
    step-10,000 evaluation on both seeds and served 98/0 and 100/0 (the preset 99/1 and 99/0),
    and the seed-mean curve reached ddpg's plateau at 0.06 of ddpg's steps (the preset 0.21);
    no preset has it until 5 seeds in both worlds have run."""

    # exploration
    noise: str = "gaussian"
    """Exploration noise: 'gaussian' or 'ou' (Ornstein-Uhlenbeck)."""
    noise_sigma: float = 0.3
    """Noise scale at the start, in action units (fractions of v_max and w_max)."""
    noise_sigma_final: float = 0.05
    """Noise scale after the decay."""
    noise_decay_steps: int = 50_000
    """Environment steps over which sigma decays linearly to its final value."""
    ou_theta: float = 0.15
    """Mean-reversion rate of the OU process, per control step."""
    near_start_share: float = 0.0
    """The share of self-play episodes whose mission is one that starts within
    ``near_start_range`` of an obstacle ahead (drawn from a seed stream of the run seed and
    the episode number, so a resumed run draws the same); the others, and every evaluation,
    keep the world's own draw. 0 is the paper's method. Why: in session 23
    (docs/results/README.md, ``scripts/collision-starts``) the cluttered world's missions
    that start within 0.9 m were 13% of the 10 served ``td3fd-crowd`` actors' final missions
    and held 69% of their collisions (13.8% of them collided, against 0.7% of those starting
    1.2 m or more away): the actor meets too few of the starts it fails on. Measured in
    session 24 (cluttered, 1,000 expert keyboard steps, 5 seeds, on one recording against
    ``td3fd-crowd`` without it): 0.3 served final evaluations of 100/0, 89/0, 86/0, 96/0 and
    98/0 (arrivals/collisions in 100, laser noise on) against 99/1, 88/12, 97/0, 95/1 and
    96/1, and met issue 13's cluttered per-seed target on 3 seeds against 2; two of its seeds
    timed out more instead (11 and 14 in 100). So ``td3fd-crowd`` has 0.3."""
    near_start_range: float = 0.9
    """Metres: a start is near for ``near_start_share`` when its nearest noise-free laser
    range (the laser looks 180 degrees ahead) is below this, the measure session 23 binned
    collisions by: 13% of the cluttered world's final-evaluation starts and 19% of the
    corridor's are within 0.9 m (``scripts/collision-starts``, session 24)."""

    # process
    pool_poll_s: float = 2.0
    """Seconds between reads of new transitions from the pool."""
    flush_steps: int = 100
    """Self-play steps buffered before they are written to the pool (and episode ends)."""
    heartbeat_s: float = 3.0
    """Seconds between heartbeats and metric rows in the pool."""
    reward_window: int = 4000
    """Steps in the moving mean of the step reward (paper: 4000)."""
    checkpoint_every: int = 5000
    """Environment steps between checkpoints."""
    eval_every: int = 5000
    """Environment steps between evaluations (run at the next checkpoint); 0 disables."""
    eval_missions: int = 20
    """Seeded random missions per evaluation (paper: 20)."""
    final_eval_missions: int = 100
    """Missions of the final evaluation a finished run gives its chosen checkpoint, once with
    the laser noise of training and once without (:func:`app.learner.evaluate.final_evaluation`):
    20 missions cannot tell 95% arrivals from 80% (their 95% intervals overlap); 0 skips it."""
    selection_candidates: int = 3
    """Checkpoints, the best by the periodic evaluation, that a finished run compares on a
    larger selection round before choosing (:mod:`app.learner.run_end`): the best of ten
    checkpoints on 20 missions each is as often the luckiest as the best. Below 2, the
    periodic evaluation chooses alone."""
    selection_missions: int = 50
    """Missions of each candidate's selection round, with the laser noise on (the robot's
    real condition, which the periodic evaluation leaves out); 0 skips the round."""

    def __post_init__(self) -> None:
        for name, typ in _field_types().items():
            value = getattr(self, name)
            ok = (
                isinstance(value, bool)
                if typ is bool
                else (isinstance(value, typ) and not isinstance(value, bool))
            )
            if typ is float and isinstance(value, int) and not isinstance(value, bool):
                object.__setattr__(self, name, float(value))
                ok = True
            if not ok:
                raise LearnerConfigError(
                    f"learner config field {name!r} must be {typ.__name__}, got {value!r}"
                )
            if typ is float and not math.isfinite(value):
                raise LearnerConfigError(
                    f"learner config field {name!r} must be a finite number, got {value!r}"
                )
        positive = (
            "hidden",
            "actor_lr",
            "critic_lr",
            "reward_scale",
            "batch_size",
            "buffer_size",
            "per_beta_steps",
            "pool_poll_s",
            "flush_steps",
            "heartbeat_s",
            "reward_window",
            "checkpoint_every",
            "near_start_range",
            "noise_decay_steps",
            "policy_delay",
            "target_noise_clip",
            "demo_share_max",
            "n_step",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise LearnerConfigError(
                    f"learner config field {name!r} must be > 0, got {getattr(self, name)!r}"
                )
        non_negative = (
            "updates_per_step",
            "learning_starts",
            "warmup_self_play_steps",
            "torch_threads",
            "per_alpha",
            "per_lambda",
            "per_eps_demo",
            "bc_weight",
            "bc_decay_updates",
            "clone_anchor_weight",
            "actor_preact_weight",
            "actor_rate_weight",
            "critic_huber_delta",
            "demo_pretrain_updates",
            "actor_warmup_updates",
            "hindsight_goals",
            "noise_sigma",
            "noise_sigma_final",
            "eval_every",
            "eval_missions",
            "final_eval_missions",
            "selection_candidates",
            "selection_missions",
            "ou_theta",
            "target_noise",
        )
        for name in non_negative:
            if getattr(self, name) < 0:
                raise LearnerConfigError(
                    f"learner config field {name!r} must be >= 0, got {getattr(self, name)!r}"
                )
        for name in (
            "gamma",
            "tau",
            "actor_average_tau",
            "per_beta0",
            "demo_quality_min",
            "demo_share_max",
            "near_start_share",
        ):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise LearnerConfigError(
                    f"learner config field {name!r} must be in [0, 1], got {getattr(self, name)!r}"
                )
        if self.crash_bootstrap_penalty > 0:
            raise LearnerConfigError(
                "learner config field 'crash_bootstrap_penalty' is a penalty: it must be <= 0, "
                f"got {self.crash_bootstrap_penalty!r}"
            )
        if self.crash_bootstrap_penalty and self.gamma >= 1.0:
            raise LearnerConfigError(
                "learner config field 'crash_bootstrap_penalty' needs gamma < 1 (its value is "
                "p / (1 - gamma))"
            )
        if self.n_step > 1 and self.crash_bootstrap_penalty:
            raise LearnerConfigError(
                "learner config fields 'n_step' > 1 and 'crash_bootstrap_penalty' cannot be "
                "combined: the crash bootstrap recognises a collision by a one-step reward"
            )
        if self.hindsight_demos and not self.hindsight_goals:
            raise LearnerConfigError(
                "learner config field 'hindsight_demos' needs 'hindsight_goals' >= 1 (the "
                "copies per episode)"
            )
        if self.clone_anchor_weight and not (
            self.demo_pretrain_mode == "clone" and self.demo_pretrain_updates
        ):
            raise LearnerConfigError(
                "learner config field 'clone_anchor_weight' needs demo_pretrain_mode='clone' "
                "and 'demo_pretrain_updates' > 0: the anchor is the cloned actor"
            )
        if not 0.0 < self.guide_share <= 1.0:
            raise LearnerConfigError(
                f"learner config field 'guide_share' must be in (0, 1], got {self.guide_share!r}"
            )
        if self.guide_share != 1.0 and self.demo_pretrain_mode != "guide":
            raise LearnerConfigError(
                "learner config field 'guide_share' needs demo_pretrain_mode='guide': it is "
                "the share of missions the guide drives"
            )
        if self.demo_pretrain_mode == "guide" and not (
            self.demo_pretrain_updates
            and self.eval_every
            and self.eval_missions
            and not self.demo_pretrain_after_warmup
        ):
            raise LearnerConfigError(
                "learner config field demo_pretrain_mode='guide' needs "
                "'demo_pretrain_updates' > 0 (the guide is cloned before the first self-play "
                "step, so not 'demo_pretrain_after_warmup') and periodic evaluations "
                "('eval_every' and 'eval_missions' > 0), which decide when the actor drives"
            )
        if self.demo_pretrain_after_warmup and not (
            self.demo_pretrain_updates and self.warmup_self_play_steps
        ):
            raise LearnerConfigError(
                "learner config field 'demo_pretrain_after_warmup' needs "
                "'demo_pretrain_updates' > 0 and 'warmup_self_play_steps' > 0: it moves the "
                "pre-training to the warm-up's end"
            )
        if self.bc_decay_updates and not self.bc_weight:
            raise LearnerConfigError(
                "learner config field 'bc_decay_updates' needs 'bc_weight' > 0: there is no "
                "cloning term to decay"
            )
        if self.n_step_demos_only and self.n_step == 1:
            raise LearnerConfigError(
                "learner config field 'n_step_demos_only' needs 'n_step' > 1: with one-step "
                "returns nothing is summed"
            )
        if self.per_eps <= 0:
            raise LearnerConfigError(
                f"learner config field 'per_eps' must be > 0 so every transition can be "
                f"sampled, got {self.per_eps!r}"
            )
        for name, choices in (
            ("noise", NOISE_KINDS),
            ("update_precision", PRECISIONS),
            ("heading_input", HEADING_INPUTS),
            ("device", DEVICES),
            ("demo_pretrain_mode", PRETRAIN_MODES),
        ):
            if getattr(self, name) not in choices:
                raise LearnerConfigError(
                    f"learner config field {name!r} must be one of {choices}, "
                    f"got {getattr(self, name)!r}"
                )
        if self.batch_size > self.buffer_size:
            raise LearnerConfigError(
                f"learner config field 'batch_size' ({self.batch_size}) exceeds "
                f"'buffer_size' ({self.buffer_size})"
            )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> LearnerConfig:
        unknown = sorted(set(values) - set(_field_types()))
        if unknown:
            raise LearnerConfigError(
                f"unknown learner config field(s): {', '.join(unknown)}; the fields are "
                f"{', '.join(sorted(_field_types()))}"
            )
        return cls(**values)

    def replace(self, **changes: Any) -> LearnerConfig:
        return self.from_dict({**self.to_dict(), **changes})

    @property
    def crash_value(self) -> float:
        """What a collision bootstraps in the TD target, in scaled reward units: the value of
        paying ``crash_bootstrap_penalty`` every step for good (0 when off)."""
        if not self.crash_bootstrap_penalty:
            return 0.0
        return self.crash_bootstrap_penalty * self.reward_scale / (1.0 - self.gamma)


def _field_types() -> dict[str, type]:
    types = {"int": int, "float": float, "bool": bool, "str": str}
    return {f.name: types[f.type] for f in dataclasses.fields(LearnerConfig)}


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    overrides: dict[str, Any] = field(default_factory=dict)


TD3_SWITCHES = {"twin_critics": True, "target_noise": 0.2, "policy_delay": 2}
"""TD3's authors' defaults (REFERENCE.md section 5); ``target_noise_clip`` keeps its 0.5."""

CROWD_SWITCHES = {
    "warmup_self_play_steps": 1000,
    "actor_preact_weight": 0.0005,
    "n_step": 5,
    "demo_quality_min": 0.1,
    "gamma": 0.98,
    "actor_rate_weight": 0.05,
    "actor_rate_turn_only": True,
    "near_start_share": 0.3,
    "updates_per_step": 0.5,
}
"""What ``td3fd-crowd`` adds to ``td3fd``, each for a failure measured with keyboard players'
demonstrations (docs/results/README.md): the warm-up for the early collapse on
demonstrations alone (session 6); the pre-activation pull for an actor whose outputs sit at
the keyboard's bounds, where ``ddpgfd`` stands still (session 12); 5-step returns for the
corridor (sessions 10-11); the minimum quality for an episode stuck beside a wall (session
11), raised from 0.05 to 0.1 for the novices' creeping drives of the default crowd mix
(scores 0.06-0.07, session 13); gamma 0.98 for the timeouts (session 13: at gamma 0.9, a
horizon of about 10 steps, the robot drove past goals and away from ones behind it); the
action-rate term on the turn for the keyboard's full-left, full-right shimmy (session 17, by
the rule set down before the seeds finished: corridor scores 92, 73, 35, 76 against 66, 59,
67, 55; cluttered 97/1 and 99/1 against 85/0 and 96/4; see ``actor_rate_turn_only``); near
starts for the collisions of missions that start close to an obstacle (session 24, by the rule
set down before the runs: 0 collisions in the 500 final missions of 5 cluttered seeds against
15; see ``near_start_share``); a gradient step every 2 own steps instead of every 5 for the
runs that learned late (session 25, by the rule set down before the runs: 490 against 408 on
(arrivals - 5 x collisions) in the 500 final missions of 5 cluttered seeds, and 5 of 5 seeds
on issue 13's target against 3; see ``updates_per_step``). Session
12 measured it without the last four (its pages' ``td3fd-warm-preact-n5q``); session 13's
pages call this one ``td3fd-crowd-g98q10`` (``td3fd-crowd-g98`` in the corridor, whose
demonstrations all score above 0.1, so the two thresholds keep the same episodes)."""

PRESETS: dict[str, Preset] = {
    "ddpg": Preset(
        "ddpg",
        "the paper's baseline: uniform replay (alpha 0), self-play only, no demonstrations",
        {"per_alpha": 0.0, "use_demos": False},
    ),
    "ddpgfd": Preset(
        "ddpgfd",
        "the paper's method: prioritized replay plus permanent human/scripted demonstrations",
        {},
    ),
    "td3": Preset(
        "td3",
        "TD3 (clipped double-Q, target policy smoothing, delayed actor updates), self-play only, "
        "uniform replay: ddpg with TD3's three switches on",
        {"per_alpha": 0.0, "use_demos": False, **TD3_SWITCHES},
    ),
    "td3fd": Preset(
        "td3fd",
        "TD3 with the paper's demonstrations and prioritized replay exactly as ddpgfd",
        dict(TD3_SWITCHES),
    ),
    "td3fd-crowd": Preset(
        "td3fd-crowd",
        "td3fd for keyboard players: 1,000 own steps before the first update, a pull that keeps "
        "the actor off its bounds, 5-step returns, gamma 0.98, no demonstration episode "
        "scoring below 0.1 (crashes, idling, creeping), a penalty on the turn's change "
        "from the previous step's (the keyboard's shimmy), and 30% of its own missions "
        "starting near an obstacle ahead (where its actors collided), with a gradient step every "
        "2 own steps instead of every 5",
        {**TD3_SWITCHES, **CROWD_SWITCHES},
    ),
}


DEFAULT_PRESET = "td3fd-crowd"
"""The dashboard's preselected preset: the best by the measurements of docs/results/."""
DEFAULT_PRESET_REASON = (
    "it is built for keyboard players' demonstrations, the input this service learns from: "
    "with 1,000 expert keyboard steps (docs/results/README.md, session 12, 5 seeds a world, "
    "quick mode) it drove in every seed of both worlds, where ddpgfd's served actor arrived in "
    "0-3 of 100 missions in 7 of 10 seeds; session 13 added gamma 0.98 and a quality minimum "
    "of 0.1, which beat session 12's version of it in the corridor (expert players) and with "
    "the default crowd mix (cluttered) on most paired seeds; session 17 added a penalty on the "
    "turn's change, which beat the version before it on 3 of 4 corridor seeds and both "
    "cluttered seeds run; session 24 added near starts (30% of its own missions start near "
    "an obstacle), whose served actors had 0 collisions in 500 final cluttered missions at 5 "
    "seeds against 15 without them; session 25 added a gradient step every 2 own steps instead "
    "of every 5, whose served actors met issue 13's cluttered target on all 5 seeds (3 "
    "without it); in the corridor (session 26, 5 seeds, 3,000 expert keyboard steps) its served "
    "actors arrived in 91-99 of 100 final missions, where ddpg's arrived on 1 seed of 5 (the "
    "95% intervals of the median apart); in the cluttered world (session 30, 3 seeds, 1,002 "
    "expert keyboard steps) it reached ddpg's plateau in a median 6,407 steps against ddpg's "
    "18,467 and its served actors arrived in 20 of 20 periodic missions against 17, both with "
    "the intervals apart"
)


def preset_config(name: str, **overrides: Any) -> LearnerConfig:
    """The preset's configuration with ``overrides`` on top (e.g. tiny networks in tests)."""
    if name not in PRESETS:
        raise LearnerConfigError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return LearnerConfig.from_dict({**PRESETS[name].overrides, **overrides})


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` from the command line, the value typed by the config field."""
    key, sep, raw = text.partition("=")
    key = key.strip().replace("-", "_")
    types = _field_types()
    if not sep or key not in types:
        raise LearnerConfigError(
            f"--set expects KEY=VALUE with KEY a learner config field, got {text!r}; the "
            f"fields are {', '.join(sorted(types))}"
        )
    typ = types[key]
    try:
        if typ is bool:
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError(raw)
            return key, raw.lower() in ("true", "1", "yes")
        return key, typ(raw)
    except ValueError:
        raise LearnerConfigError(f"--set {key}: {raw!r} is not a valid {typ.__name__}") from None
