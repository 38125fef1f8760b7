"""One run on this host: the chunk loop (``runner``), checkpoints, the seed axis on devices,
the watchdog and ``--procs`` sweeps. It drives the pure program of ``nsjax.trainer`` and
writes the run directory (``nsjax.driver.rundir``)."""
