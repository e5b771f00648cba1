"""Pure, batched massive-MIMO physics (docs/design.md, physics).

Every function takes tensors with any leading batch shape ``[...]`` and works on CPU or CUDA.
Units are in the names: ``_m`` metres, ``_w`` watts, ``_db`` / ``_dbm`` decibels, ``_rad``
radians. Channel convention: ``E|h|^2 = Nt * beta``, so MRT's array gain is ``Nt``.
"""

from uav_torchrl.physics.channel import (
    SPEED_OF_LIGHT_M_S,
    association,
    bs_geometry,
    channel_from_phasors,
    large_scale_gain,
    noise_power_w,
    path_phasors,
    pathloss_db,
    rician_channel,
    rician_paths,
    synthesize_channel,
    ula_steering,
    wavelength_m,
)
from uav_torchrl.physics.link import (
    RSS_HIGH_DBM,
    RSS_LOW_DBM,
    gram_matrices,
    BEAMFORMERS,
    power_allocation_w,
    precoded_gains,
    received_power_matrix_w,
    rss_bucket,
    served_columns,
    served_gram,
    served_precoded_gains,
    served_received_power_w,
    served_width,
    sinr,
    w_to_dbm,
    dbm_to_w,
)

__all__ = [
    "SPEED_OF_LIGHT_M_S",
    "RSS_HIGH_DBM",
    "RSS_LOW_DBM",
    "association",
    "bs_geometry",
    "channel_from_phasors",
    "dbm_to_w",
    "gram_matrices",
    "large_scale_gain",
    "noise_power_w",
    "path_phasors",
    "pathloss_db",
    "BEAMFORMERS",
    "power_allocation_w",
    "precoded_gains",
    "received_power_matrix_w",
    "rician_channel",
    "rician_paths",
    "synthesize_channel",
    "rss_bucket",
    "served_columns",
    "served_gram",
    "served_precoded_gains",
    "served_received_power_w",
    "served_width",
    "sinr",
    "ula_steering",
    "w_to_dbm",
    "wavelength_m",
]
