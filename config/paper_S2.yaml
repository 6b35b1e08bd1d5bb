# Subject file for the paper's identified S2 model (Table 2 of the paper).
# Use with: ros2 run wrist_fes wiener_pid --ros-args --params-file <this file>
# Gains: placeholders (kp 0.5, ki 5.0), NOT tuned; on the virtual person they oscillate
# between 0 us and pw_max. Before any use, tune a copy (`wrist-fes tune <copy>`) or, better,
# identify the person (identification node or `wrist-fes demo`) and use that subject file.
/**:
  ros__parameters:
    subject:
      id: paper_S2  # subject code (no names)
    model:
      structure: wiener1  # model structure
      sample_time_s: 0.02  # s; model sample time
      delay_samples: 0  # samples; pure input delay nk beyond one sample
      linear_b: [1.0]  # -; B(z) coefficients b0, b1, ...
      linear_f: [0.9821]  # -; F(z) = 1 - f1 z^-1 - f2 z^-2 ...: f1, f2, ...
      input_gain: [1.0]  # -; Hammerstein input polynomial c1, c2, ... on u/350 ([1.0]: identity)
      sigmoid_a_deg: 62.3  # deg; sigmoid ceiling a (Eq. 2)
      sigmoid_b: 1327.0  # linear-block units; sigmoid scale b (Eq. 2)
      sigmoid_x0: 7870.0  # linear-block units; sigmoid centre x0 (Eq. 2)
    stimulation:
      pw_max_us: 271.0  # us; pulse-width ceiling
      amplitude_ma: 25.0  # mA; constant current amplitude
      frequency_hz: 50.0  # Hz; pulse rate
    safety:
      angle_max_deg: 67.3  # deg; flexion above this stops stimulation
      feedback_timeout_s: 0.1  # s; angle older than this stops stimulation
    control:
      kp: 0.5  # us per linear-block unit; proportional gain
      ki: 5.0  # us/s per linear-block unit; integral gain
      kd: 0.0  # us*s per linear-block unit; derivative gain
      n: 20.0  # 1/s; derivative filter coefficient N
      feedforward: true  # add the inverse static model as feedforward
      slew_us_per_s: 0.0  # us/s; pulse-width slew limit (0: none)
