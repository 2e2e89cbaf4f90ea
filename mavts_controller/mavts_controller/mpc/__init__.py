"""The nominal NMPC (42) of the load: ``model`` (dynamics (21), RK4), ``problem`` (multiple shooting),
``solver`` (Gauss-Newton SQP on HPIPM, IPOPT), ``terminal`` (the terminal laws (47)-(52) on the NMPC state),
``types`` (settings and results), ``configure`` (settings from an airframe), ``worker`` (the NMPC in its own
process). ``nominal_mpc.NominalMpc`` is built once from an ``MpcConfig`` and stepped with ``solve``.

No re-exports here: importing a submodule runs this file, and a re-export of ``NominalMpc`` would make every
submodule import depend on all of them.
"""
