"""Target course distance and angles: S_t, theta_St (eq. 2-3), T_H (eq. 4) and the vertical target angle T_V,
and the track guidance beyond the paper (``Track``: waypoints, line of sight). Defined once in
``fnn_torch.track``, which the vehicle-side runtime shares; the simulator's names for them.
"""

from fnn_torch.track import (  # noqa: F401  (re-exported)
    GUIDANCE,
    Guidance,
    Track,
    horizontal_target_angle,
    target_angles,
    target_course_angle,
    target_course_distance,
    target_elevation,
    vertical_target_angle,
    wrap_deg,
)
