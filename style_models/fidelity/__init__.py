"""Style fidelity, measured: the paper's two experiments as a reproducible evaluation, with baselines.

``sctest evaluate-style MODEL [MODEL ...] --demos DIR --out DIR`` (``cli``)
drives the dataset's held-out scenes with every generated user (LORD persons,
few-shot persons at K = 1, 3, 10, the behaviour-cloning and CVAE baselines)
and with the synthetic generator itself at other seeds (the ceiling), and
compares each with the synthetic person it imitates (``figures``). It also
rolls every model forward from the first frames of recorded trajectories
(``prerecorded``, the paper's Fig. 5). Figures are computed per training
seed (one MODEL directory each) and reported with their spread
(``evaluate``); ``plots`` draws them and ``report`` writes the table.
See docs/fidelity.md. Torch and matplotlib are imported only where used.
"""
