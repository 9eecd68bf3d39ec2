"""Parameter estimation: the Fourier-difference objective (paper Eq. 9), the expert-database start (Eq. 10)
and iterative fitting."""
