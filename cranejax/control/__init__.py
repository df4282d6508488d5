"""Controllers: the shared interface (``base``), the paper's adaptive
output-feedback law (``adaptive``, with its barrier and gains) and the LQR
baseline (``lqr``)."""
