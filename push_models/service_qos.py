"""The QoS of the PredictPush service, for the model server and every client of it.

The default service QoS keeps the last 10 samples. Fast DDS sends every response on one reply
topic that all clients' readers match, and a reliable writer that keeps only the last 10 drops
an unacknowledged response once ten newer ones are written: with 8 busy clients on a loaded
2-core machine about one reply in a hundred was lost that way (test/test_load.py). Keeping the
last 100 leaves room for every client's unacknowledged replies (KEEP_ALL was tried too: the
writer then blocks while its history is full and the round trips got slower).
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

PREDICT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
