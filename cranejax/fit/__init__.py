"""Plant identification from recorded runs (``cranejax fit``; docs/fit.md).

``config`` reads fit.toml, ``logs`` reads and checks CSV logs, ``model`` is
the windowed open-loop replay with its Jacobian and the Levenberg–Marquardt
solve, ``run`` assembles a fit, ``report`` writes its outputs, ``synth``
makes synthetic logs from a "true" crane.  Imported only by the command and
by whoever uses it (it needs optimistix and the tuning package's constraint
layer).
"""
