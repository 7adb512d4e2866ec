"""DSP side: control laws as pure step functions (float reference and bit-true fixed point), the
Q-format core and the target's cycle-cost model."""
