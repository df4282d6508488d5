"""The project's studies: scripts that use ``cranejax`` and ``tuning`` to answer a
question, each a ``python -m studies.NAME`` command, each writing its results
under ``--out`` (or beside the docs that quote them).  Nothing in ``cranejax``
or ``tuning`` imports them.

    main_job        the paper's law and a swing-aware law tuned side by side, judged on
                    held-out moves (the README's main command; docs/main_job/)
    horizon_study   gradient norm against horizon, and which remedies help (docs/tuning.md)
    linear_bound    the best robust swing decay of the paper's control structure (docs/tuning.md)
    swing_bound     the same with the swing-aware laws' term, against the controllers' Jacobian
    integral_bound  decay rates of the integral law, integrators included (docs/friction_laws.md)
    dither_study    the searches behind docs/tuning/robust/friction_swing_dither*.json
                    (docs/friction_laws.md)
"""
