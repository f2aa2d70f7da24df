# Scenario "optimal": Study's 'optimal' time-domain case: g1 = 0.2, g2 = -0.2, tau_d = T/4, tau_v = T/2.
# Time is dimensionless; delays in natural periods T = 2 pi / sqrt(d1).
# Load with: --ros-args --params-file config/optimal.yaml (both nodes read it).
# Generated from gear_ros/core/scenarios.py by `make config`: edit presets there.
/**:
  ros__parameters:
    # PlantParams
    d1: 0.463
    d2: 0.01604
    eta: 0.16
    f0: 0.215
    f: 0.2
    kf: 0.2
    sigma: 0.0
    dt: 0.01
    x_limit: 1000.0
    # ControllerParams
    g1: 0.2
    g2: -0.2
    tau_d_T: 0.25
    tau_v_T: 0.5
    u_max: 0.0
    enabled: true
    max_delay_T: 1.0
