"""Training the two-agent policy (paper Sec. IV-A, V-B) with Evolution Strategies.

Not imported by :mod:`rlorca`: agents run the policy in numpy, torch is for training only.
This ``__init__`` imports nothing, so the numpy parts below load without torch.

=============================  ======  ===================================================
module                         torch?  holds
=============================  ======  ===================================================
:mod:`.episodes`               no      how training and validation episodes are drawn
:mod:`.problem`                no      the two-agent problem: constants, rewards, and the
                                       reference episode logic (one episode, numpy)
:mod:`.env`                    no      the same problem as a Gymnasium environment
:mod:`.torch_bicycle`          yes     torch twin of :mod:`rlorca.dynamics.bicycle`
:mod:`.torch_observation`      yes     torch twin of :mod:`rlorca.observation`
:mod:`.torch_policy`           yes     torch twin of :class:`rlorca.policy.Policy`, one set
                                       of weights per population member
:mod:`.rollout`                yes     the episode logic batched over members x episodes
:mod:`.es`                     no      centred ranks, Adam, the ES gradient estimate
:mod:`.trainer`                yes     the training loop: validation, checkpoints, export
=============================  ======  ===================================================

``docs/training.md`` describes the problem, the constants and the command ``swarm train``.
"""
