"""Strobe → output latency of a build, from the named constants (the table in docs/howto.md).

The sample strobe latches every encoder (phase 0 of the period); the firmware's commands commit
before the apply point and take effect at the end of phase ``APPLY_DELAY_CYCLES`` = d (the
firmware model writes :data:`~deltaservo.sim.model_loop.DEFAULT_APPLY_DELAY_CYCLES`; the
register resets to 0, immediate apply). Then:

* DAC: the ``applied`` pulse in the clock after phase d, the update owed and the DAC master started
  2 clocks later, LDAC low ``hdl.dac.start_to_ldac_cycles(channels, DAC_SCLK_DIV)`` clocks after
  the start: ``d + 3 + start_to_ldac`` clocks after the strobe (the first DAC's channels: at most
  4 per AD5754R);
* PWM: the new duties are sampled at the next counter turn (the middle of a PWM period) and show
  at the start of the following period, ``top + 2 .. 3·top + 2`` clocks after they are presented
  (``hdl/pwm.py``; which one depends on where the apply point falls in the PWM period);
* the PWM-only closed loop adds the plant's averaging (``sim/pwm_drive.py``): one plant step.

``python -m deltaservo.sim.latency`` prints the Markdown table for the default and a 100 MHz build.
"""

from __future__ import annotations

from dataclasses import dataclass

from deltaservo.hdl.dac import start_to_ldac_cycles
from deltaservo.hdl.top import DAC_CHANNELS

__all__ = ["Latency", "latency", "markdown_table", "DAC_START_CYCLES"]

#: clocks from the end of apply phase d to the DAC master's start: the applied pulse, the owed
#: flag, the registered start (hdl/top.py)
DAC_START_CYCLES = 3


@dataclass(frozen=True)
class Latency:
    """One build's latencies in clocks and microseconds after the strobe."""

    clk_hz: int
    apply_delay_cycles: int
    dac_ldac_cycles: int | None
    pwm_min_cycles: int | None
    pwm_max_cycles: int | None

    def us(self, cycles: int | None) -> str:
        return "-" if cycles is None else f"{cycles} ({1e6 * cycles / self.clk_hz:.2f} µs)"


def latency(build, sample_rate_hz: float, apply_delay_cycles: int) -> Latency:
    """The latencies of ``build`` (a :class:`deltaservo.sim.project.Build`) with the apply point at
    ``apply_delay_cycles``."""
    rm = build.register_map(sample_rate_hz)
    d = apply_delay_cycles
    dac = pwm_lo = pwm_hi = None
    if rm.has_dac:
        sclk_div = rm.definition("DAC_SCLK_DIV").reset
        dac = d + DAC_START_CYCLES + start_to_ldac_cycles(min(DAC_CHANNELS, rm.n_axes), sclk_div)
    if rm.has_pwm:
        top = rm.definition("PWM_TOP_CYCLES").reset
        pwm_lo, pwm_hi = d + 1 + top + 2, d + 1 + 3 * top + 2
    return Latency(rm.clk_hz, d, dac, pwm_lo, pwm_hi)


def markdown_table() -> str:
    """The latency table of docs/howto.md: the default build and a 100 MHz one, firmware apply point."""
    from deltaservo.sim.model_loop import DEFAULT_APPLY_DELAY_CYCLES
    from deltaservo.sim.project import Build

    rows = [
        "| build | APPLY_DELAY_CYCLES | strobe → LDAC (DAC out) | strobe → first PWM period, new duty |",
        "|---|---|---|---|",
    ]
    for label, build in (
        ("default: 3 axes, 50 MHz, both", Build()),
        ("3 axes, 100 MHz, both", Build(clk_hz=100_000_000)),
    ):
        lat = latency(build, 1000.0, DEFAULT_APPLY_DELAY_CYCLES)
        rows.append(
            f"| {label} | {lat.us(lat.apply_delay_cycles)} | {lat.us(lat.dac_ldac_cycles)} | "
            f"{lat.us(lat.pwm_min_cycles)} .. {lat.us(lat.pwm_max_cycles)} |"
        )
    return "\n".join(rows)


if __name__ == "__main__":  # pragma: no cover
    print(markdown_table())
