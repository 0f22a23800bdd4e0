"""A tiny oscillating-flow case (90 grains, a coarse grid) shared by the case tests.

``TINY_FLOW.format(u0=...)`` is the case file's text; the drive amplitude is left open.
"""

TINY_FLOW = """
[case]
name = "tiny_flow"
kind = "oscillating-flow"

[geometry]
n_cross = 16
n_axial = 24

[[species]]
name = "S"
diameter = 0.002
density = 1996.4
count = 60

[[species]]
name = "L"
diameter = 0.003
density = 1996.4
count = 30

[contact]
k_n = 5000.0
restitution = 0.5
friction = 0.5

[drive]
u0 = {u0}
period = 0.18

[coupling]
substeps = 100
force_updates = 4

[bed]
max_time = 0.3

[run]
periods = 0.3
metrics_interval = 0.009
snapshot_interval = 0.018
checkpoint_interval = 0.018
seed = 2
"""
