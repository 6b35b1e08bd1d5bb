# Subject file for the paper's identified S2 model (Table 2 of the paper).
# Gains: a conservative placeholder, NOT verified on any person: integral action only
# (plain law, ki 0.617 us/s per deg), the tuner's fallback design for this model
# (gain margin >= 3, phase margin >= 60 deg, delay margin >= 0.1 s over its plant set);
# stable but slow on every virtual subject (test/control/test_shipped_gains.py).
# wiener_pid refuses it (control.verified: none). For a person: identify (identification
# node or `wrist-fes demo`), `wrist-fes tune` the file, then `wrist-fes check` it.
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
      kp: 0.0  # us per linear-block unit; proportional gain
      ki: 0.617  # us/s per linear-block unit; integral gain
      kd: 0.0  # us*s per linear-block unit; derivative gain
      n: 20.0  # 1/s; derivative filter coefficient N
      feedforward: false  # add the inverse static model as feedforward
      slew_us_per_s: 0.0  # us/s; pulse-width slew limit (0: none)
      mode: plain  # control law: wiener (sigmoid inverse, paper Fig. 3) or plain (PID on degrees; gains in us per deg)
      offset_us: 0.0  # us; dead-zone offset: pulse width added under the PID while the reference is above 0 deg (recruitment threshold compensation; needs feedforward false, below pw_max)
      verified: none  # fingerprint of the subject, model, stimulation and control values whose gains wrist-fes check verified on the person (none: never; wiener_pid refuses closed-loop control unless it matches)
    oscillation:
      window_s: 3.0  # s; oscillation guard window: sign changes and error growth are counted within it
      amplitude_deg: 1.5  # deg; oscillation guard band: an error sign change counts from beyond +-this to beyond the other side
      sign_changes: 4  # count; error sign changes within the window that make an oscillation
      growth_deg: 8.0  # deg; rise of |error| within the window at a constant reference that makes a growing error
      gain_factor: 0.5  # -; first event: every PID gain times this; a later event stops stimulation
