# stabmon default configuration: the default vehicle (a mid-size front-wheel-drive estate car)
# on the project's own database dbc/stabmon.dbc.
#
# Units are in the key names (…_kmh, …_deg, …_s) or stated in the comments;
# everything inside the program is SI. Relative paths are relative to this
# file. Unknown keys are errors; `stabmon check-config FILE` validates a file
# and its mapping against the database.

# --- CAN bus -----------------------------------------------------------------
bus:
  # python-can interface and channel; null = python-can's own config files /
  # environment (CAN_INTERFACE, CAN_CHANNEL). `stabmon run --interface
  # socketcan --channel vcan0` overrides both.
  interface: null
  channel: null
  bitrate: 500000                # [bit/s] classic CAN
  fd: false
  receive_own_messages: false
  options: {}                    # extra keyword arguments for can.Bus
  command_period_s: 0.01         # monitor cycle = MonitorCommand period (100 Hz)
  diagnostics_period_s: 0.05     # MonitorDiagnostics / MonitorMargins / MonitorFriction period (20 Hz)

# --- CAN databases ----------------------------------------------------------
database:
  path: ../dbc/stabmon.dbc       # inputs (any format cantools reads: dbc, kcd, sym, arxml)
  output_path: null              # database with MonitorCommand etc.; null = same as path
  strict: true                   # cantools strict loading (overlapping signals are errors)
  command_message: MonitorCommand
  diagnostics_messages: [MonitorDiagnostics, MonitorMargins, MonitorFriction]

# --- mapping: canonical signals <- database messages/signals -----------------
mapping:
  # supervision defaults for every mapped message (README: The CAN database and the mapping)
  defaults:
    timeout_periods: 3.0         # message timeout = 3 x its cycle time
    max_counter_delta: 2         # counter jump 2..this = OK_SOME_LOST, more = WRONG_SEQUENCE
    failure_window: 8            # frames looked at for debouncing
    failures_to_invalid: 2       # counter/CRC/length failures in the window that invalidate the message
    good_frames_to_recover: 3    # consecutive good frames needed to become valid again
    check_length: true           # DLC must equal the database length
    check_range: true            # decoded values outside the database min/max are RANGE

  # The three-cycle rule (README: Guarantees): while ACTIVE, a message's
  # timeout is the shorter of its own and its period + 2 monitor cycles, so its
  # loss aborts within 3 cycles of the first missing frame (50 Hz: 40 ms
  # instead of 60 ms). active_timeout_s sets it per message; long_timeout_reason
  # states why a message may take longer (or need not abort) and keeps its
  # own timeout; check-config lists both.
  #
  # per-message protection. e2e_p01: AUTOSAR E2E Profile 1 (CRC8 SAE J1850,
  # poly 0x1D, over data ID low byte, high byte, then the payload without the
  # CRC byte; counter 0..14). data_id must match the database attribute
  # E2EDataID where the database has one (0x1000 + CAN ID in dbc/stabmon.dbc).
  messages:
    WheelSpeeds:       {protection: e2e_p01, counter_signal: WheelSpeeds_Counter, crc_signal: WheelSpeeds_CRC, data_id: 0x10B0}
    YawRateAccel:      {protection: e2e_p01, counter_signal: YawRateAccel_Counter, crc_signal: YawRateAccel_CRC, data_id: 0x10B1}
    SteeringAngle:     {protection: e2e_p01, counter_signal: SteeringAngle_Counter, crc_signal: SteeringAngle_CRC, data_id: 0x10B2}
    InsMotion:         {protection: e2e_p01, counter_signal: InsMotion_Counter, crc_signal: InsMotion_CRC, data_id: 0x10B8,
                        long_timeout_reason: "gates nothing while estimators.sideslip_source is not measured: side-slip and speed are estimated from the other inputs"}
    ExcitationRequest: {protection: e2e_p01, counter_signal: ExcitationRequest_Counter, crc_signal: ExcitationRequest_CRC, data_id: 0x10C0}
    EngineStatus:      {protection: e2e_p01, counter_signal: EngineStatus_Counter, crc_signal: EngineStatus_CRC, data_id: 0x1100}
    BrakePressures:    {protection: e2e_p01, counter_signal: BrakePressures_Counter, crc_signal: BrakePressures_CRC, data_id: 0x1110}
    BrakePedal:        {protection: e2e_p01, counter_signal: BrakePedal_Counter, crc_signal: BrakePedal_CRC, data_id: 0x1111}
    EscAbsStatus:      {protection: e2e_p01, counter_signal: EscAbsStatus_Counter, crc_signal: EscAbsStatus_CRC, data_id: 0x1118}
    FrictionEstimate:  {protection: e2e_p01, counter_signal: FrictionEstimate_Counter, crc_signal: FrictionEstimate_CRC, data_id: 0x1200,
                        long_timeout_reason: "optional input: without it the monitor judges the region at the conservative activation.default_friction"}
    # the monitor's own outputs: counter (and CRC) filled in on every frame sent
    MonitorCommand:     {protection: e2e_p01, counter_signal: MonitorCommand_Counter, crc_signal: MonitorCommand_CRC, data_id: 0x1080}
    MonitorDiagnostics: {protection: counter, counter_signal: MonitorDiagnostics_Counter}   # plain 4-bit counter 0..15
    MonitorMargins:     {protection: counter, counter_signal: MonitorMargins_Counter}
    MonitorFriction:    {protection: counter, counter_signal: MonitorFriction_Counter}

  # canonical name -> message.signal. unit: the signal's physical unit on the
  # bus (null = take it from the database); it is converted to the canonical SI
  # unit (wheel speeds km/h -> rad/s through vehicle.wheel_radius_m).
  # sign: -1 flips the sign convention to ISO 8855. qualifier: a signal of the
  # same message whose value must be in ok_values for the signal to be valid.
  signals:
    wheel_speed_fl: {message: WheelSpeeds, signal: WheelSpeed_FL, unit: km/h}
    wheel_speed_fr: {message: WheelSpeeds, signal: WheelSpeed_FR, unit: km/h}
    wheel_speed_rl: {message: WheelSpeeds, signal: WheelSpeed_RL, unit: km/h}
    wheel_speed_rr: {message: WheelSpeeds, signal: WheelSpeed_RR, unit: km/h}
    yaw_rate:       {message: YawRateAccel, signal: YawRate, unit: deg/s, qualifier: {signal: YawRateAccel_Qualifier, ok_values: [0]}}
    accel_x:        {message: YawRateAccel, signal: LongitudinalAccel, unit: m/s^2, qualifier: {signal: YawRateAccel_Qualifier, ok_values: [0]}}
    accel_y:        {message: YawRateAccel, signal: LateralAccel, unit: m/s^2, qualifier: {signal: YawRateAccel_Qualifier, ok_values: [0]}}
    steering_wheel_angle: {message: SteeringAngle, signal: SteeringWheelAngle, unit: deg, qualifier: {signal: SteeringAngle_Qualifier, ok_values: [0]}}
    steering_wheel_rate:  {message: SteeringAngle, signal: SteeringWheelRate, unit: deg/s, qualifier: {signal: SteeringAngle_Qualifier, ok_values: [0]}}
    engine_torque:  {message: EngineStatus, signal: EngineTorque, unit: Nm}
    engine_speed:   {message: EngineStatus, signal: EngineSpeed, unit: rpm}
    gear:           {message: EngineStatus, signal: EngineGear, unit: "-"}
    front_axle_torque: {message: EngineStatus, signal: FrontAxleTorque, unit: Nm}
    brake_pressure_fl: {message: BrakePressures, signal: BrakePressure_FL, unit: bar}
    brake_pressure_fr: {message: BrakePressures, signal: BrakePressure_FR, unit: bar}
    brake_pressure_rl: {message: BrakePressures, signal: BrakePressure_RL, unit: bar}
    brake_pressure_rr: {message: BrakePressures, signal: BrakePressure_RR, unit: bar}
    brake_pressure_master: {message: BrakePedal, signal: MasterCylinderPressure, unit: bar}
    brake_pedal:    {message: BrakePedal, signal: BrakePedalPressed, unit: "-"}
    esc_active:     {message: EscAbsStatus, signal: EscActive, unit: "-"}
    abs_active:     {message: EscAbsStatus, signal: AbsActive, unit: "-"}
    tcs_active:     {message: EscAbsStatus, signal: TcsActive, unit: "-"}
    friction_estimate: {message: FrictionEstimate, signal: RoadFriction, unit: "-"}
    friction_quality:  {message: FrictionEstimate, signal: RoadFrictionQuality, unit: "-"}
    excitation_request: {message: ExcitationRequest, signal: ExcitationRequested, unit: "-"}
    excitation_active:  {message: ExcitationRequest, signal: ExcitationActive, unit: "-"}
    requested_torque:   {message: ExcitationRequest, signal: RequestedTorque, unit: Nm}
    requested_bias:     {message: ExcitationRequest, signal: RequestedFrontBias, unit: "-"}
    requested_front_torque: {message: ExcitationRequest, signal: RequestedFrontTorque, unit: Nm}
    requested_rear_torque:  {message: ExcitationRequest, signal: RequestedRearTorque, unit: Nm}
    sideslip_angle:   {message: InsMotion, signal: SideslipAngle, unit: deg, qualifier: {signal: InsMotion_Qualifier, ok_values: [0]}}
    lateral_velocity: {message: InsMotion, signal: LateralVelocity, unit: m/s, qualifier: {signal: InsMotion_Qualifier, ok_values: [0]}}
    ground_speed:     {message: InsMotion, signal: GroundSpeed, unit: km/h, qualifier: {signal: InsMotion_Qualifier, ok_values: [0]}}

  # canonical signals computed from mapped ones (used where a database only
  # carries the alternative form, e.g. T and b_f from front/rear torques:
  # T = front - rear, b_f = front / T; README: Stability regions).
  derived: {}
  #  requested_torque: {function: excitation_torque, inputs: [requested_front_torque, requested_rear_torque]}
  #  requested_bias:   {function: excitation_front_bias, inputs: [requested_front_torque, requested_rear_torque]}

# --- vehicle, driveline, brakes --------------------------------------------------
vehicle:
  mass_kg: 1850.0
  yaw_inertia_kgm2: 3100.0
  lf_m: 1.15
  lr_m: 1.72
  cog_height_m: 0.55
  track_front_m: 1.58
  track_rear_m: 1.58
  wheel_radius_m: 0.32
  wheel_inertia_kgm2: 1.0
  steering_ratio: 15.8
  cornering_stiffness_front_npr: 160000.0
  cornering_stiffness_rear_npr: 190000.0
  slip_stiffness_front_n: 180000.0
  slip_stiffness_rear_n: 120000.0
  # driving resistances of the 5-DoF model (0 disables; the bicycle models
  # and the region table are built without them)
  drag_coefficient_area_m2: 0.0  # Cd*A
  air_density_kgpm3: 1.2
  rolling_resistance: 0.0        # coefficient f_rr

driveline:
  gear_ratios: [5.25, 3.03, 1.95, 1.46, 1.22, 1.00, 0.81, 0.67]
  final_drive_ratio: 3.33
  efficiency: 0.90
  engine_inertia_kgm2: 0.18
  # gear assumed for a speed (reflected engine inertia in the analysis and
  # the region builder): the highest gear keeping the engine at least this fast
  min_engine_speed_rpm: 1300.0

brakes:
  gain_front_nm_per_bar: 25.0
  gain_rear_nm_per_bar: 12.0

# --- models and monitor -------------------------------------------------------
tires:
  model: magic_formula

estimators:
  propulsion_source: engine
  sideslip_source: auto
  # the tires' rolling resistance, taken off the torque balance's axle Fx
  # (f_rr Fz: about 70 N on the rear axle); the region table's models run
  # without driving resistances (vehicle.rolling_resistance 0). A passenger
  # car tire on asphalt: 0.008-0.015
  rolling_resistance: 0.010

monitors:
  rear_slip:
    limit_mode: tire_peak
    safety_factor: 0.8
  envelope:
    gates: false
  beta_phase_plane:
    gates: false
  # cross-signal plausibility: a failed check counts as an invalid signal
  # (reason implausible_signal: never ACTIVATE, ABORT within 3 cycles)
  plausibility:
    enabled: true
    cycles_to_fail: 2              # consecutive failing cycles (at most 3)
    wheel_speed_tol_mps: 2.0       # fastest wheel vs the second fastest, vx vs the fastest:
    wheel_speed_tol_rel: 0.25      #   tolerance = 2 m/s + 25 % of the speed
    ay_tol_mps2: 2.5               # |ay - vx r| when steady (wheels agree, small yaw accel / steering rate)
    steady_yaw_accel_radps2: 0.3
    steady_steering_rate_degps: 30.0
    steady_min_speed_mps: 5.0
    brake_tol_bar: 30.0            # front wheels vs master; rear above master + requested rear braking
    request_torque_tol_nm: 50.0    # requested T vs |front| + |rear| (when both forms are mapped)
    request_bias_tol: 0.1          # requested b_f vs |front| / T
    request_min_torque_nm: 50.0
    redundant_pressure_tol_bar: 10.0  # per-axle pressure vs the mean of its wheels

activation:
  speed_min_kmh: 18.0             # ACTIVATE only above (the table starts at 15 km/h: room for the excitation to brake the car)
  speed_max_kmh: 120.0
  default_friction: 0.3
  required_margin: 0.02          # normalized region margin to ACTIVATE (one state cell = 0.05)
  activate_debounce_cycles: 3    # a request passes every gate this many cycles in a row before ACTIVATE
  abort_debounce_cycles: 3       # grid crossings of the inputs and near misses of the state, before ABORT
  rear_lock_slip: -0.15
  rear_lock_time_s: 0.05
  max_duration_s: 3.0
  holdoff_s: 2.0

table:
  path: regions_default.npz

# --- authenticated frames (SecOC style) -----------------------------------------
# Off by default. With a key file (32 hexadecimal digits; keep it out of the
# repository) the request is read from ExcitationRequestSecured and each of
# its frames must carry a 32-bit truncated AES-128 CMAC and a fresh
# freshness value (forged: auth_failed, replayed or stale: freshness); map the
# excitation_* and requested_* signals to that message and set
# database.command_message: MonitorCommandSecured, which the monitor signs.
security:
  key_file: null
  authenticated_messages: []
  sign_command: true
  freshness_window: 16           # frames a freshness value may run ahead (lost frames)

# --- logging --------------------------------------------------------------------
logging:
  level: info                    # debug | info | warning | error
  json: false                    # structured JSON lines instead of text
  health_period_s: 10.0          # periodic health line
