"""``mpo.rl``: the thesis's RL chapters made runnable.

    networked.py   networked MDPs on a graph: K agents, local states and actions, neighbour coupling kappa,
                   the Dobrushin coefficients of Assumption 4.1, exact global V and Q for small K (chapter 2)
    dnpg.py        decentralized natural policy gradient (chapter 2, Algorithms 1 and 2) and its centralized twin
    checks.py      the chapter's claims measured: Q/V decay with r, optimality gap against r, cost against K,
                   kappa = 0 equals K independent NPG runs
    recipe.py      ``kind: rl`` recipes; runner.py and cli.py: ``mpo rl RECIPE``, which runs the recipe's method:
                   dnpg_run.py (with dnpg_report.py's tables and plots), ampo_run.py, ampo_search.py, pmd_search.py
    projections.py omega-potentials (phi, phi^-1, h) and Bregman projections onto the simplex (chapter 3)
    tabular.py     small finite MDPs solved exactly, tabular policy mirror descent / AMPO, NPG and projected
                   Q-ascent as references (chapters 3 and 4)

Everything here imports numpy at module level only; JAX loads inside the functions that need it, so
``import mpo`` stays light.
"""
