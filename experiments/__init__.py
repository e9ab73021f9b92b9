"""The paper's experiments and the ``sacrifice`` command line, the top of the layering:

    sacrifice_env   the environment library: config, core, models, geometry, trajectories,
                    analytic, count_mdp, evaluate, the PettingZoo and TorchRL adapters,
                    render; it imports none of the others
    baselines       the hand-designed strategies (imports sacrifice_env)
    train           MAPPO and IPPO with TorchRL (imports sacrifice_env and baselines)
    experiments     the comparisons, sweeps, figures and ``sacrifice reproduce`` built from
                    all three, and the command line (``sacrifice``, ``python -m experiments``)

``tests/test_layering.py`` keeps the imports running one way.
"""
