"""The simulation's fidelity: each simulated experiment's figure beside the source's.

`table` turns the experiments' results into rows and the table of
docs/simulation-fidelity.md (``cell bench fidelity``); the experiments themselves are
`robot` (thesis ch. 7 and 8), `tracker` (the LTD800 and ION specifications), `drill`
(thesis figs. 8.4-8.5) and `module` (the hexapod's positioning, figs. 8.1 and 8.6). They
drive the pure simulation of `devices.sim`, which knows nothing of them.
"""
