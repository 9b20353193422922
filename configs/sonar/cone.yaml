# Each beam sampled as a 6 deg half-angle cone of 7 rays, reporting the nearest echo.
defaults:
  - default
  - _self_
cone_half_angle_deg: 6.0
cone_rays: 7
