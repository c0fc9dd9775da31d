"""The error raised for bad Talk2Radar/VoD input files."""


class Talk2RadarDataError(ValueError):
    """Bad or missing input data; the message names the file and the problem."""
