"""cocotb co-simulation of the generated ServoCore Verilog against the plant and firmware model.

Modules: :mod:`.tb_top` (the Verilog testbench top with clock, encoder emulators, DAC receiver
and PWM measurement), :mod:`.build` (generation and cached builds for Icarus or Verilator),
:mod:`.tb` (the cocotb-side testbench: time base, pins, monitors), :mod:`.bus` (Wishbone master),
:mod:`.encoder_driver` (edges onto the encoder emulators), :mod:`.closed_loop` (the cocotb test body),
:mod:`.faults` (fault scenarios). See ``docs/cosim.md``.
"""
