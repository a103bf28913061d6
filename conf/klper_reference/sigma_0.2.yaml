# @package buffer
# The paper's isotropic reference N(0, sigma I) with sigma = 0.2 (a variance).
reference: isotropic
sigma: 0.2
