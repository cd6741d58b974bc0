"""The learner: DDPG with prioritized replay and permanent human/scripted demonstrations.

Modules: ``config`` (every number, presets ``ddpg`` and ``ddpgfd``), ``networks`` (actor and
critic), ``sum_tree`` and ``replay`` (prioritized replay with a demo region), ``noise``,
``ddpg`` (one gradient step and its priorities), ``trainer`` (self-play, pool tailing,
heartbeats, checkpoints, evaluation, resume), ``checkpoint``, ``policy`` (``load_policy`` for
deployment), ``evaluate`` (``navcoach eval``), ``export`` (``navcoach export``),
``learn_cmd`` (``navcoach learn``) and ``bench`` (``navcoach bench learner``). It reads and
writes only through ``app.storage.pool`` and drives the world only through ``NavEnv``.
"""
