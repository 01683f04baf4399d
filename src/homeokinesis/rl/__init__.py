"""Self-organised exploration for off-policy RL (DEP-RL's schemes on Stable-Baselines3).

Needs the ``rl`` extra (``pip install 'homeokinesis[rl]'``: stable-baselines3, torch).
:mod:`.schemes` decides who acts, :mod:`.explorer` steps one batched controller of any
rule for all envs, :mod:`.agents` puts its actions into SB3's SAC and TD3, :mod:`.wrappers`
gives it muscle or joint sensors and ends episodes on non-finite physics,
:mod:`.myolegs` is a muscle task, :mod:`.run` the run directory. Usage: docs/rl.md.
Nothing is imported here, so ``homeokinesis.rl.cli`` stays light for the CLI.
"""
