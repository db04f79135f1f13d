# Example: stabmon on a Hyundai/Kia C-CAN, using the community database
# hyundai_2015_ccan.dbc of commaai/opendbc (not copied into this repository:
# `pip install opendbc` installs it; the pkg: prefix below finds it there).
#
# What this shows: a mapping for a database other than our own, with the
# car's units (km/h, Deg, Bar, %, rpm) converted to SI, a yaw rate whose unit
# the database leaves empty, a derived engine torque, messages without cycle
# times (period_s set here), plain alive counters, and the stabmon add-on
# messages (excitation request, friction estimate, monitor outputs) placed on
# IDs this database does not use.
#
# Not verified on a vehicle: the cycle times below are assumptions and the
# sign conventions of YAW_RATE / LAT_ACCEL / SAS_Angle must be checked in a
# steady left turn (yaw_rate, accel_y and steering_wheel_angle all > 0 after
# conversion); flip with `sign: -1` where needed. Hyundai's own 4-bit
# checksums are not checked (their algorithm is not E2E Profile 1), only the
# alive counters of ESP12 and SAS11. The IDs chosen for the add-on messages
# are free in this database, which is not necessarily the whole bus: check
# with candump on the car. Vehicle parameters are placeholders for a compact
# front-wheel-drive car: replace them with the real car's, then build its
# region table (stabmon build-table --config THIS_FILE). The table beside this
# file, regions_hyundai_2015.npz, is that command's output for the
# placeholders; once a parameter changes, check-config reports it as built
# for other parameters until it is rebuilt.

bus:
  interface: socketcan
  channel: can0

database:
  path: pkg:opendbc/dbc/hyundai_2015_ccan.dbc
  extra_paths: [../../dbc/stabmon.dbc]      # ExcitationRequest, FrictionEstimate
  output_path: ../../dbc/stabmon.dbc        # MonitorCommand, MonitorDiagnostics, MonitorMargins

mapping:
  messages:
    WHL_SPD11: {period_s: 0.02}             # counter is split in two 2-bit fields: not supervised
    ESP12:     {period_s: 0.02, protection: counter, counter_signal: ESP12_AliveCounter, counter_modulus: 16}
    SAS11:     {period_s: 0.01, protection: counter, counter_signal: MsgCount, counter_modulus: 16}
    EMS11:     {period_s: 0.01}
    EMS12:     {period_s: 0.01}             # multiplexed: TQ_STND arrives in variant MUL_CODE = 3
    TCU12:     {period_s: 0.01}
    TCS11:     {period_s: 0.01}
    TCS13:     {period_s: 0.02}
    # stabmon add-on messages from dbc/stabmon.dbc (E2E protection from its attributes)
    ExcitationRequest: {frame_id: 0x0C0}
    FrictionEstimate:  {frame_id: 0x201}
    MonitorCommand:    {frame_id: 0x082}

  signals:
    wheel_speed_fl: {message: WHL_SPD11, signal: WHL_SPD_FL, unit: km/h}
    wheel_speed_fr: {message: WHL_SPD11, signal: WHL_SPD_FR, unit: km/h}
    wheel_speed_rl: {message: WHL_SPD11, signal: WHL_SPD_RL, unit: km/h}
    wheel_speed_rr: {message: WHL_SPD11, signal: WHL_SPD_RR, unit: km/h}
    yaw_rate:       {message: ESP12, signal: YAW_RATE, unit: deg/s}   # database states no unit
    accel_x:        {message: ESP12, signal: LONG_ACCEL, unit: m/s^2}
    accel_y:        {message: ESP12, signal: LAT_ACCEL, unit: m/s^2}
    brake_pressure_master: {message: ESP12, signal: CYL_PRES, unit: bar}
    steering_wheel_angle:  {message: SAS11, signal: SAS_Angle, unit: deg}
    engine_speed:   {message: EMS11, signal: N, unit: rpm}
    aux_indicated_torque_fraction: {message: EMS11, signal: TQI_ACOR, unit: "%"}
    aux_standard_torque:           {message: EMS12, signal: TQ_STND, unit: Nm}
    gear:           {message: TCU12, signal: CUR_GR, unit: "-"}
    esc_active:     {message: TCS11, signal: ESP_CTL, unit: "-"}
    abs_active:     {message: TCS11, signal: ABS_ACT, unit: "-"}
    tcs_active:     {message: TCS11, signal: TCS_CTL, unit: "-"}
    brake_pedal:    {message: TCS13, signal: DriverBraking, unit: "-"}
    excitation_request: {message: ExcitationRequest, signal: ExcitationRequested}
    excitation_active:  {message: ExcitationRequest, signal: ExcitationActive}
    requested_front_torque: {message: ExcitationRequest, signal: RequestedFrontTorque}
    requested_rear_torque:  {message: ExcitationRequest, signal: RequestedRearTorque}
    friction_estimate: {message: FrictionEstimate, signal: RoadFriction}
    friction_quality:  {message: FrictionEstimate, signal: RoadFrictionQuality}

  derived:
    # engine torque = indicated torque (fraction of the standard torque) x standard torque
    engine_torque:    {function: product, inputs: [aux_indicated_torque_fraction, aux_standard_torque]}
    # T and b_f from the separate axle requests: T = front - rear, b_f = front / T
    requested_torque: {function: excitation_torque, inputs: [requested_front_torque, requested_rear_torque]}
    requested_bias:   {function: excitation_front_bias, inputs: [requested_front_torque, requested_rear_torque]}

vehicle:
  mass_kg: 1450.0
  yaw_inertia_kgm2: 2250.0
  lf_m: 1.05
  lr_m: 1.65
  cog_height_m: 0.52
  track_front_m: 1.56
  track_rear_m: 1.57
  wheel_radius_m: 0.31
  steering_ratio: 13.7
  cornering_stiffness_front_npr: 130000.0
  cornering_stiffness_rear_npr: 150000.0

driveline:
  gear_ratios: [4.21, 2.64, 1.80, 1.39, 1.00, 0.77]
  final_drive_ratio: 3.51

table:
  path: regions_hyundai_2015.npz
  grid:                          # the grid its table was built on
    mu: [0.2, 0.35, 0.6, 1.0]
    speed_kmh: [15, 20, 30, 45, 60, 80, 100, 120]
    lateral_utilization: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
    rear_utilization: [0.0, 0.25, 0.45, 0.55, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0]
    front_utilization: [0.0, 0.3, 0.6, 0.85]
