# @package buffer
# The paper's isotropic reference N(0, sigma I) with sigma = 0.05 (a variance).
reference: isotropic
sigma: 0.05
