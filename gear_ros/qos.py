"""QoS shared by the plant, controller, recorder and replayer."""
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

# Loop topics: reliable (lockstep must not lose a command); 1000 deep, so a reader stalled for
# up to 1 s at 1 kHz (the recorder, the controller filling its delay line) loses nothing.
GEAR_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=QoSReliabilityPolicy.RELIABLE,
                      durability=QoSDurabilityPolicy.VOLATILE)

# Diagnostics and /clock, as their usual publishers offer them.
DIAGNOSTICS_QOS = QoSProfile(depth=10)
CLOCK_QOS = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT)
