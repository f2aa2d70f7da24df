# Chain preset 'lab' (gear_ros/loop/presets.py: sources there), dimensionless; scales: b = 30 um, 1 / omega_n = 88.5 us, k0 b = 1650 N.
/**:
  ros__parameters:
    seed: 0
    # sensor: noise_rms_um = 0.01, resolution_um = 0.005, rate_hz = 50000.0, filter_order = 2, cutoff_hz = 10000.0, delay_ms = 0.02, derive_velocity = True, derive_cutoff_hz = 5000.0
    sensor.noise_rms: 0.0003333333333333333
    sensor.noise_density: 0.0
    sensor.bias: 0.0
    sensor.bias_walk: 0.0
    sensor.resolution: 0.00016666666666666666
    sensor.rate: 4.4247875942130115
    sensor.filter_order: 2
    sensor.cutoff: 5.560352079869941
    sensor.filter_damping: 0.7071067811865475
    sensor.delay: 0.2259995488388769
    sensor.dropout: 0.0
    sensor.derive_velocity: true
    sensor.derive_cutoff: 2.7801760399349704
    sensor.v_noise_rms: 0.0
    sensor.v_noise_density: 0.0
    sensor.v_bias: 0.0
    sensor.v_bias_walk: 0.0
    sensor.v_resolution: 0.0
    # actuator: dead_time_ms = 0.01, u_max_n = 1800.0, slew_n_per_s = 3000000.0, bw_alpha = 0.12, bw_beta_per_n = 0.01, bw_gamma_per_n = 0.002, order = 2, bandwidth_hz = 5000.0, stroke_um = 38.0, stiffness_n_per_um = 100.0
    actuator.dead_time: 0.11299977441943845
    actuator.u_max: 1.0909090909090908
    actuator.slew_rate: 0.16090136706229133
    actuator.bw_alpha: 0.12
    actuator.bw_beta: 16.5
    actuator.bw_gamma: 3.3000000000000003
    actuator.order: 2
    actuator.bandwidth: 2.7801760399349704
    actuator.damping: 0.7071067811865475
    actuator.stroke: 1.2666666666666664
    actuator.stiffness: 1.8181818181818181
    # load: sigma_n = 5.0, tau_c_ms = 0.5
    load.sigma: 0.0030303030303030303
    load.tau_c: 5.649988720971922
    load.kf2: 0.0
    load.kf3: 0.0
