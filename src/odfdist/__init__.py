"""odfdist: the Overlapping Decomposed Filter of Park and Lee for INS initial alignment.

Pure numerics live in ``model``, ``analysis``, ``decomposition`` and ``filters`` and
import nothing from the distributed runtime.
"""

__version__ = "0.1.0"
