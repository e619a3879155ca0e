# sea-daemon calibration of cpea-sim-01 (2026-12-12T08:23:36Z); written by `sea calibrate`.
# `apply` is what the daemon overrides in its config; everything else is the record.
format: sea-calibration/1
id: cpea-sim-01@2026-12-12T08:23:36Z
actuator_id: cpea-sim-01
created: '2026-12-12T08:23:36Z'
protocol_version: '1.0'
package_version: 0.1.0
hardware:
  gear_ratio: 100.0
  motor_encoder_counts_per_turn: 2000
  spring_encoder_bits: 19
  rate_hz: 1000.0
apply:
  actuator.spring_stiffness: 4950.414
  actuator.motor_inertia_motor: 6.25064e-05
  actuator.motor_damping_motor: 0.00010229
  control.dfm_offset: -0.02996
  control.omega_q_hz: 7.022
source: simulator (lockstep)
firmware:
  drive: 1.0.0
  spring: 1.0.0
  tsensor: 1.0.0
duration_s: 48.069
parameters:
  K_s:
    value: 4950.413840797142
    sigma: 1.024815418360951
    unit: N m/rad
    nominal: 5445.0
    residual_rms: 0.031490228908804284
  offset:
    value: 1.0003022982766077
    sigma: 0.0009508527730348621
    unit: N m
    residual_rms: 0.031490228908804284
    note: direction-dependent DFM offset amplitude
  offset_width:
    value: 0.3012269087677502
    sigma: 0.0009928668244131558
    unit: N m
    residual_rms: 0.031490228908804284
    note: tanh width of its flip
  hysteresis:
    value: -0.00013946515882194243
    sigma: 0.00030182636481029855
    unit: N m
    residual_rms: 0.031490228908804284
    note: flips with the loading direction
  dfm_offset:
    value: -0.029960335013352837
    sigma: 0.0003018256480451386
    unit: N m
  spring_zero:
    value: -6.052086952093779e-06
    sigma: 6.096978106309936e-08
    unit: rad
  J_m:
    value: 6.250640583130567e-05
    sigma: 1.29523594660436e-08
    unit: kg m^2
    nominal: 7.5e-05
    residual_rms: 0.020267446765868467
    side: motor
  B_m:
    value: 0.0001022895658993039
    sigma: 5.494665371367114e-08
    unit: N m s/rad
    nominal: 0.00012276
    residual_rms: 0.020267446765868467
    side: motor
  coulomb_motor:
    value: -6.175549590304772e-07
    sigma: 3.3918035361338316e-06
    unit: N m
    side: motor
    source: slow ramps
  drive_torque_gain:
    value: 1.0000347262277545
    sigma: 9.792313372882684e-05
    unit: ''
    nominal: 1.0
  natural_frequency_hz:
    value: 14.163762019522673
    sigma: 6.452419263296308e-05
    unit: Hz
  damping_ratio:
    value: 0.009194292651059038
    sigma: 4.557186603249647e-06
    unit: ''
  tsensor_offset:
    value: -0.00033481399222654067
    sigma: 0.0004626168326063048
    unit: N m
  spring_tare:
    value: 0.0
    sigma: 0.0
    unit: rad
  H:
    value: 2.6214400000000007
    unit: ''
    source: observed quanta and noise at rest
  H_resolution:
    value: 2.6214399999999998
    unit: ''
    source: configured resolutions
  omega_q_hz:
    value: 7.022318562144994
    unit: Hz
    nominal: 5.0
quality:
  spring_residual_rms: 0.031490228908804284
  spring_linear_residual_rms: 0.451704756779469
  spring_nonlinearity: 0.000153223818515428
  spring_samples: 23999
  spring_effective_samples: 10887.54271964042
  motor_residual_rms: 0.020267446765868467
  motor_vaf: 0.9996086940383051
  motor_validation_rms: 0.020168648280494347
  motor_validation_vaf: 0.999625304337798
  motor_delay_samples: 1
  encoder_check_J_ratio: 0.9980385191778685
  encoder_check_B_ratio: 0.9704459774194854
  encoder_check_residual_rms: 0.05905456481774963
noise:
  motor_quantum: 3.141592653589783e-05
  spring_quantum: 1.1984224905356531e-05
  tsensor_quantum: 0.0009999999999994458
  motor_rest_std: 0.0
  spring_rest_std: 0.0
  tsensor_rest_std: 0.019632621200263923
  spring_noise_beyond_quantization: 0.0
tuning:
  omega_q_hz: 7.022318562144994
  criterion_hz: 9.976311574844402
  kick_limit_hz: 7.022318562144994
  predicted_rmse: 0.19326384013173797
  predicted_rmse_min: 0.18224377068594358
  predicted_rmse_nominal: 0.2252045453054719
  predicted_dfm_rmse: 1.0004488964581038
  nominal_hz: 5.0
  interior_optimum: true
plan:
  tare_s: 2.0
  ramp_torque: 6.0
  ramp_rate: 2.0
  ramp_cycles: 2
  preload: 3.0
  excitation_amplitude: 0.42000000000000004
  excitation_s: 8.0
  excitation_band_hz:
  - 0.5
  - 30.0
  excitation_spacing_hz: 0.5
  settle_s: 1.0
  validation: true
warnings: []
dfm_table:
  theta_s:
  - -0.0014356229696855685
  - -0.0013743503145591928
  - -0.0013130776594328173
  - -0.001251805004306441
  - -0.0011905323491800623
  - -0.0011292596940536614
  - -0.0010679870389270997
  - -0.0010067143837993286
  - -0.0009454417286624978
  - -0.000884169073457785
  - -0.000822896417744451
  - -0.0007616237582201678
  - -0.0007003510701415569
  - -0.0006390781681138713
  - -0.0005778036630376296
  - -0.0005165171473156239
  - -0.0004551406690337146
  - -0.00039309179138811436
  - -0.00032609668074503516
  - -0.0002266183215761072
  - -1.4921753934631104e-05
  - 0.0002047387968584333
  - 0.00030894709721465723
  - 0.00037675164921073523
  - 0.0004389123825155218
  - 0.0005003038593630611
  - 0.0005615923780906804
  - 0.0006228671505165325
  - 0.0006841400882259209
  - 0.0007454127810667293
  - 0.0008066854412265901
  - 0.0008679580970247504
  - 0.0009292307522407844
  - 0.0009905034073791259
  - 0.0010517760625070988
  - 0.0011130487176336874
  - 0.0011743213727600918
  - 0.001235594027886471
  - 0.0012968666830128475
  - 0.001358139338139223
  - 0.0014194119932655989
  delta:
  - 1.0003022982766074
  - 1.0003022982766074
  - 1.0003022982766083
  - 1.0003022982766048
  - 1.0003022982765888
  - 1.0003022982764653
  - 1.0003022982755434
  - 1.0003022982686351
  - 1.0003022982168783
  - 1.0003022978290765
  - 1.0003022949233902
  - 1.0003022731519273
  - 1.0003021100247262
  - 1.000300887761064
  - 1.0002917297436418
  - 1.0002231140591933
  - 0.9997091464730445
  - 0.995866523770337
  - 0.9675380007771017
  - 0.7784039546874515
  - 0.033743336185839926
  - -0.7503422947372704
  - -0.9628915071466673
  - -0.9952270998171011
  - -0.999623454323217
  - -1.0002116710162525
  - -1.0002902024074136
  - -1.0003006839160475
  - -1.0003020828189055
  - -1.0003022695209545
  - -1.0003022944387894
  - -1.0003022977644003
  - -1.000302298208247
  - -1.000302298267484
  - -1.0003022982753906
  - -1.0003022982764458
  - -1.0003022982765861
  - -1.0003022982766048
  - -1.0003022982766083
  - -1.0003022982766083
  - -1.0003022982766074
  residual_rms: 0.02636160529447897
  applied: false
  note: DFM correction (control.estimators.LookupTableCorrection); the daemon does not apply it
report: config/calibration/cpea-sim-01-report/report.md
