"""Studies built on the interface (:mod:`jaxsph.api`): calibration by gradient descent, the water
budget, the stability and accuracy-cost studies, the demo, the figures, and one table writer."""
