"""Plant models: the uncertain rate dynamics as an LFT and the generalized plants of the thesis."""
