"""raytrack.channel: from traced paths to channel responses and receiver measurements.

Stages: :mod:`~raytrack.channel.cir` (taps, band-limited CIR, CFR; absolute delays and
frequencies), :mod:`~raytrack.channel.baseband` (the same in Sionna RT's conventions:
``(a, tau)``, baseband frequencies, ``normalize_delays``),
:mod:`~raytrack.channel.metrics` (delay spread, K-factor, power),
:mod:`~raytrack.channel.toa` (TOA as a noisy band-limited receiver measures it),
:mod:`~raytrack.channel.rss` (received signal strength), :mod:`~raytrack.channel.pathloss`
(closed-form Friis / log-distance models) and :mod:`~raytrack.channel.radiomap`.
"""

from raytrack.channel.baseband import baseband_cfr, baseband_cir, baseband_subcarrier_frequencies
from raytrack.channel.cir import (
    BandLimitedCIR,
    band_limited_cir,
    cfr,
    pulse_energy_s,
    pulse_period_s,
    pulse_shape,
    subcarrier_frequencies,
    taps,
)
from raytrack.channel.metrics import (
    PowerDelayProfile,
    first_delay_s,
    k_factor_db,
    mean_excess_delay_s,
    pdp,
    rms_delay_spread_s,
    total_power,
)
from raytrack.channel.pathloss import (
    LogDistanceFit,
    distance_from_rss_m,
    fit_log_distance,
    free_space_path_loss_db,
    log_distance_path_loss_db,
    log_distance_rss_dbm,
)
from raytrack.channel.radiomap import RadioMap, radio_map, save_png
from raytrack.channel.rss import received_power, rss_dbm
from raytrack.channel.toa import ToaLabels, ToaMeasurement, causality_margin_s, measure_toa, toa_labels

__all__ = [
    "BandLimitedCIR", "LogDistanceFit", "PowerDelayProfile", "RadioMap", "ToaLabels", "ToaMeasurement",
    "band_limited_cir", "baseband_cfr", "baseband_cir", "baseband_subcarrier_frequencies", "causality_margin_s",
    "cfr", "distance_from_rss_m", "first_delay_s", "fit_log_distance",
    "free_space_path_loss_db", "k_factor_db", "log_distance_path_loss_db", "log_distance_rss_dbm",
    "mean_excess_delay_s", "measure_toa", "pdp", "pulse_energy_s", "pulse_period_s", "pulse_shape", "radio_map",
    "received_power", "rms_delay_spread_s", "rss_dbm", "save_png", "subcarrier_frequencies", "taps",
    "toa_labels", "total_power",
]

# Multipath components (raytrack.channel.mpc): extraction from CIRs and MPC files.
from raytrack.channel.mpc import MpcTable, MultipathComponents, delay_crlb_s, extract_mpc, read_mpc  # noqa: E402

__all__ += ["MpcTable", "MultipathComponents", "delay_crlb_s", "extract_mpc", "read_mpc"]

# Doppler per path and the channel over time (raytrack.channel.doppler).
from raytrack.channel.doppler import Slabs, doppler_hz, sampling_times_s, time_varying_cir  # noqa: E402

__all__ += ["Slabs", "doppler_hz", "sampling_times_s", "time_varying_cir"]
