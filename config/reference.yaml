# The reference node: joint 4 square wave 5 <-> 25 Nm, period 2 s (paper §5.1, Fig. 9-10).
# For the harmonic tracking of Fig. 11: waveform: sine, offset: 25, amplitude: 20,
# frequency: 0.1 or 1.0.
reference:
  ros__parameters:
    joint: joint4
    waveform: square
    low: 5.0
    high: 25.0
    period: 2.0
    offset: 25.0
    amplitude: 20.0
    frequency: 0.1
    frequency_end: 1.0
    sweep_time: 10.0
    start_time: 0.0
