"""Bit-true, event-driven Python model of :class:`~deltaservo.hdl.top.ServoCore` (no simulator).

The model reproduces, cycle for cycle, what the processor reads on the Wishbone bus and what the
plant gets from the pins, but jumps over the clocks in which nothing happens, so a 1 s closed loop
at 50 MHz costs a few hundred thousand Python operations instead of 50 M simulated clocks.

Time
    Integer ``sync`` clock cycles. Cycle 0 is the first cycle after reset (the Amaranth
    simulator's state before its first clock edge); "in cycle *t*" means set before the clock
    edge that ends cycle *t*. The model only moves forward: every call names a cycle at or after
    :attr:`ServoCoreModel.now` (the one clock: the cycle the model is in, and the earliest cycle an
    input may name), and inputs for a cycle must be given before the model is asked about any
    later cycle. :attr:`ServoCoreModel.next_request_cycle` is the earliest cycle for the next
    bus request.

Inputs
    * :meth:`~ServoCoreModel.set_encoder` / :meth:`~ServoCoreModel.add_encoder_events` /
      :meth:`~ServoCoreModel.add_encoder_arrays` (fastest): raw ``a, b, index`` pin levels of
      one axis from a cycle on (the level the first synchroniser stage samples at the end of
      that cycle). Levels set for cycle 0 are the resting levels after reset. Clean quadrature
      (one phase changing, the same phase again no sooner than the filter length) is summed in
      bulk; glitches, illegal steps, index changes and filter changes take an exact per-event
      path. Decoders are resolved only when their state is latched (strobe) or touched (clear,
      index arm).
    * :meth:`~ServoCoreModel.set_estop`: raw ``estop_n`` level from a cycle on (1 after reset).
    * :meth:`~ServoCoreModel.write` / :meth:`~ServoCoreModel.read`: one Wishbone B4 classic
      request (``cyc & stb``) in a cycle *n*; a write is in its register from cycle
      *n* + ``WRITE_EFFECT_CYCLES``, a read returns the value the register held in cycle *n*
      (the bank acks it, with that data, after one wait state). A master must wait for the
      ack, so two requests are >= ``BUS_ACCESS_CYCLES`` cycles apart (both from
      :mod:`deltaservo.hdl.regmap`). APPLY_DELAY_CYCLES and WATCHDOG_STROBES act from one clock
      after they read back (``APPLY_DELAY_LATENCY_CYCLES``, ``WATCHDOG_STROBES_LATENCY_CYCLES``).
      Addresses come from :attr:`ServoCoreModel.regmap` (:mod:`deltaservo.hdl.regmap`).

Outputs (lists of records in cycle order, filled as the model advances)
    * :attr:`~ServoCoreModel.dac_updates`: :class:`DacUpdate` per served DAC update: the cycle
      ``start`` was served, the first cycle ``ldac_n`` is low (every channel's output changes
      then, all at once) and the signed codes. :attr:`~ServoCoreModel.dac_frames`: every 24-bit
      SPI frame (init frames included) with the cycle ``sync_n`` falls.
    * :attr:`~ServoCoreModel.pwm_loads`: :class:`PwmLoad` each time the compare set, signs, top
      or off state loaded at a period boundary differs from the previous one (complete up to
      the cycle given to :meth:`~ServoCoreModel.flush_pwm`); :meth:`~ServoCoreModel.pwm_pins`
      rebuilds the pin waveforms cycle by cycle (slow; for verification).
    * :attr:`~ServoCoreModel.active_changes` (command set in force), :attr:`~ServoCoreModel.
      drive_enable_changes`, :attr:`~ServoCoreModel.irq_changes`: ``(cycle, value)``.
    * :meth:`~ServoCoreModel.next_strobe_cycle` predicts the next sample strobe.

Assumptions
    The hardware version modelled is the one in this tree (``hdl/top.py`` and the cores it
    instantiates); ``tests/test_model.py`` checks the model against the Amaranth simulation of
    it. The model does not store pin waveforms of the DAC SPI or PWM outputs on the hot path,
    only the frames, updates and compare loads that define them. Counters that the hardware
    could only reach after 2**32 cycles (edge timers) saturate as in hardware. Its speed is
    measured by ``bench/bench_fpga_model.py`` (figures in docs/performance.md).

Modules, one per core of ``hdl/`` (each mirrors the module of the same name there)
    :mod:`.core` (``top.py``: the inputs and the scheduler), :mod:`.bank`, :mod:`.timebase`,
    :mod:`.command`, :mod:`.safety`, :mod:`.dac`, :mod:`.pwm`, :mod:`.quadrature`; the output
    records and the input error are in :mod:`.records`.
"""

from deltaservo.hdl.model.core import ServoCoreModel
from deltaservo.hdl.model.records import SYNC_STAGES, DacFrame, DacUpdate, ModelInputError, PwmLoad

__all__ = ["ServoCoreModel", "ModelInputError", "DacUpdate", "DacFrame", "PwmLoad", "SYNC_STAGES"]
