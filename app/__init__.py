"""stridelab: a web server for perceptual experiments on noise in animated human running."""

__version__ = "0.1.0"
