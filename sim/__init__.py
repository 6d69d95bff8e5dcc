"""Simulated world and devices for episervo: scene, ideal camera, holonomic base, scenarios.

The folder is ``sim/``; the package installs as ``episervo_sim`` (a generic ``sim`` would
collide with a user's own). Imported by its folder name, it says so."""

if __name__ == "sim":
    from episervo.program.renamed import refuse_old_name

    refuse_old_name("sim", "episervo_sim", "the simulation package")
