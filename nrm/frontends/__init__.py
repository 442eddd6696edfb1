"""Front ends: the ``nrm`` command line, figures, the demo and the paper
reproduction."""
