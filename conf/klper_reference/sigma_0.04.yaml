# @package buffer
# The isotropic reference N(0, sigma I) with sigma = 0.04: the paper's 0.2 read as a standard
# deviation (0.2^2), where the rest of the grid reads sigma as a variance (Eq. 14).
reference: isotropic
sigma: 0.04
