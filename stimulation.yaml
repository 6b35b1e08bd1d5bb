# virtual subject S1: the identification session (ramps to the 350 us ceiling)
/**:
  ros__parameters:
    stimulation:
      amplitude_ma: 25.0  # mA; constant current amplitude (the stimulator is configured with it)
      frequency_hz: 50.0  # Hz; pulse rate (the stimulator is configured with it)
      pw_max_us: 350.0  # us; pulse-width ceiling
