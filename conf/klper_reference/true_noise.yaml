# @package buffer
# The true-noise reference N(0, diag(exploration std^2)); sigma is unused.
reference: exploration_noise
