"""The small transient scene the CLI and case-file tests share: 3-D coupled density, smoothing 2.

``TRANSIENT`` ends with ``relaxation_time`` in ``[transient]``: a test appends its own ``t_end``,
snapshots and cells.
"""

TRANSIENT = """
[model]
dimension = 3
[p0]
law = "free_volume"
p0_ref = 0.99
phi_ref = 0.60
phi_max = 0.64
[density]
profile = "coupled"
phi_inf = 0.60
delta_phi = 0.03
rate_scale = 0.05
smoothing = 2.0
[transient]
relaxation_time = 10.0
"""
