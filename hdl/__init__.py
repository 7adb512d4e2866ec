"""FPGA side: Amaranth cores for encoder decoding, the sample strobe, synchronous DAC/PWM output,
safety, and the register map (the one home of every register address)."""
