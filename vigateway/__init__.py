"""vigateway: the safe vehicle interface between an autonomous-driving stack and a DBW vehicle.

``import vigateway`` imports nothing heavy: the message model and the safety core are imported
from their modules (``vigateway.messages``, ``vigateway.safety``).
"""

__version__ = "0.1.0"
