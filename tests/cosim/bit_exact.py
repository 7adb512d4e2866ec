"""The bit-exactness claim shared by the closed-loop and fault tests: a co-simulated run and the
model backend's run of the same loop agree on t0, every latched count, every command, every
voltage and drive-enable level the plant got per boundary, every interrupt's DSP cycles and every
missed deadline."""

import numpy as np


def assert_same_loop(cos, mod):
    assert cos.meta.t0_cycles == mod.meta.t0_cycles
    np.testing.assert_array_equal(cos.counts, mod.counts)
    np.testing.assert_array_equal(cos.u_v, mod.u_v)
    np.testing.assert_array_equal(cos.meta.plant_voltage_v, mod.meta.plant_voltage_v)
    np.testing.assert_array_equal(cos.meta.drive_enable, mod.meta.drive_enable)
    np.testing.assert_array_equal(cos.meta.dsp_cycles, mod.meta.dsp_cycles)
    assert cos.meta.missed_deadlines == mod.meta.missed_deadlines
