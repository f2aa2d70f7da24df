"""QoS shared by the plant, controller, recorder and replayer."""
from gear_ros.core.params import LOOP_HISTORY
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

# Loop topics: reliable (lockstep must not lose a command); LOOP_HISTORY (4000) deep, so a
# reader stalled for up to 4 s at 1 kHz loses nothing (README: lockstep demo recording). Not
# above ~5000: a lagging KEEP_ALL recorder would then block the publisher.
GEAR_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=LOOP_HISTORY,
                      reliability=QoSReliabilityPolicy.RELIABLE,
                      durability=QoSDurabilityPolicy.VOLATILE)

# Diagnostics and /clock, as their usual publishers offer them.
DIAGNOSTICS_QOS = QoSProfile(depth=10)
CLOCK_QOS = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT)
