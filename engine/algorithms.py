"""The algorithms TEACHER can tune out of the box, as parameter spaces."""

from __future__ import annotations

from knowledge_base.space import Parameter, ParameterSpace
from stereo import parameters as stereo_parameters


def stereo_space() -> ParameterSpace:
    """Table 5.1's space for the multi-channel edgel matcher, with table 6.1's seeds."""
    return ParameterSpace(
        name="edgel-stereo",
        channel=tuple(Parameter(**d) for d in stereo_parameters.CHANNEL_PARAMETERS),
        min_channels=stereo_parameters.MIN_CHANNELS,
        max_channels=stereo_parameters.MAX_CHANNELS,
        ordered=(("low", "high"),),
        named=dict(stereo_parameters.SEEDS),
        doc="multi-channel edgel stereo matcher (thesis 5.1)",
    )
