"""Ask/tell optimizers: the paper's GA, CMA-ES (pycma) and random search."""
