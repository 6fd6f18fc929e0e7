"""How often the multipath extractor resolves a path that trails a stronger one, against the
share :func:`raytrack.tracking.mpc_kernel.resolved_share` that the reflections' term gives it.

    python benchmarks/bench_mpc_resolution.py [--trials 300] [--seed 1]

Two paths in one band-limited CIR (raised cosine, roll-off 0.5, as ``raytrack simulate``
makes them; 2 samples per 1/B): the direct one at a per-sample SNR of 20 or 30 dB, the
second ``r`` times weaker in amplitude with a random phase, ``gap × 1/B`` later, in white
in-band noise. :func:`raytrack.channel.mpc.extract_mpc` at its defaults (P_FA 1 % per CIR);
the second path counts as resolved when a component other than the earliest lies within
0.5/B of it. With ``first_path="explained"`` the term scores that path with
``resolved_share(gap, 1.5/B) · P``: the rest of its detection lies in the direct path's pulse.
"""

from __future__ import annotations

import argparse

import numpy as np

from raytrack.channel.cir import BandLimitedCIR, pulse_energy_s, pulse_shape
from raytrack.channel.mpc import add_receiver_noise, extract_mpc
from raytrack.tracking.mpc_kernel import resolved_share

B, FS, PULSE, ROLLOFF, T = 1e9, 2e9, "raised_cosine", 0.5, 200
TIME_S = (np.arange(T) - 40) / FS
GAPS = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0)


def resolved_fraction(snr_db: float, ratio: float, gap: float, trials: int, rng: np.random.Generator) -> float:
    t1 = TIME_S[0] + rng.uniform(60, 62, trials) / FS
    t2 = t1 + gap / B
    phase = np.exp(2j * np.pi * rng.uniform(size=trials))
    pulses = pulse_shape(TIME_S[None] - t1[:, None], B, PULSE, ROLLOFF) + ratio * phase[:, None] * pulse_shape(
        TIME_S[None] - t2[:, None], B, PULSE, ROLLOFF)
    cir = BandLimitedCIR(time_s=TIME_S, h=10 ** (snr_db / 20) * pulses, bandwidth_hz=B, sample_rate_hz=FS, carrier_hz=6e9, pulse=PULSE,
                         rolloff=ROLLOFF, pulse_energy_s=pulse_energy_s(B, PULSE, ROLLOFF))
    mpc = extract_mpc(add_receiver_noise(cir, 1.0, rng), 1.0)
    hits = 0
    for i in range(trials):
        later = np.sort(mpc.of(i).delay_s)[1:]
        hits += bool(len(later) and np.min(np.abs(later - t2[i])) < 0.5 / B)
    return hits / trials


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print("gap × 1/B".ljust(22) + "".join(f"{g:>6.2f}" for g in GAPS))
    print("resolved_share".ljust(22) + "".join(f"{resolved_share(g / B, 1.5 / B):>6.2f}" for g in GAPS))
    for snr_db in (20.0, 30.0):
        for ratio in (0.3, 0.6, 1.0):
            row = [resolved_fraction(snr_db, ratio, g, args.trials, rng) for g in GAPS]
            print(f"{snr_db:.0f} dB, r = {ratio:.1f}".ljust(22) + "".join(f"{x:>6.2f}" for x in row))


if __name__ == "__main__":
    main()
