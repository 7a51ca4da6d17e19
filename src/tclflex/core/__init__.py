"""The bottom layer: array types, the 2020 cost, device physics shared by the layers above, the structural
protocols the layers meet at, the package's exceptions and atomic file writes. It imports nothing of tclflex."""
