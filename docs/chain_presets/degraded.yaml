# Chain preset 'degraded' (gear_ros/loop/presets.py: sources there), dimensionless; scales: b = 30 um, 1 / omega_n = 88.5 us, k0 b = 1650 N.
/**:
  ros__parameters:
    seed: 0
    # sensor: noise_rms_um = 0.3, resolution_um = 0.1, bias_um = 0.2, bias_walk_um_rts = 0.5, rate_hz = 10000.0, filter_order = 1, cutoff_hz = 2000.0, delay_ms = 0.2, dropout = 0.01, derive_velocity = True, derive_cutoff_hz = 1000.0
    sensor.noise_rms: 0.009999999999999998
    sensor.noise_density: 0.0
    sensor.bias: 0.006666666666666666
    sensor.bias_walk: 0.00015678696789332778
    sensor.resolution: 0.003333333333333333
    sensor.rate: 0.8849575188426023
    sensor.filter_order: 1
    sensor.cutoff: 1.112070415973988
    sensor.filter_damping: 0.7071067811865475
    sensor.delay: 2.259995488388769
    sensor.dropout: 0.01
    sensor.derive_velocity: true
    sensor.derive_cutoff: 0.556035207986994
    sensor.v_noise_rms: 0.0
    sensor.v_noise_density: 0.0
    sensor.v_bias: 0.0
    sensor.v_bias_walk: 0.0
    sensor.v_resolution: 0.0
    # actuator: dead_time_ms = 0.1, u_max_n = 200.0, slew_n_per_s = 500000.0, bw_alpha = 0.15, bw_beta_per_n = 0.01, bw_gamma_per_n = 0.002, order = 1, bandwidth_hz = 1000.0
    actuator.dead_time: 1.1299977441943845
    actuator.u_max: 0.12121212121212122
    actuator.slew_rate: 0.026816894510381883
    actuator.bw_alpha: 0.15
    actuator.bw_beta: 16.5
    actuator.bw_gamma: 3.3000000000000003
    actuator.order: 1
    actuator.bandwidth: 0.556035207986994
    actuator.damping: 0.7071067811865475
    actuator.stroke: 0.0
    actuator.stiffness: 0.0
    # load: sigma_n = 20.0, tau_c_ms = 1.0
    load.sigma: 0.012121212121212121
    load.tau_c: 11.299977441943843
    load.kf2: 0.0
    load.kf3: 0.0
