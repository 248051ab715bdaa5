"""The QoS of the PredictPush service, for the model server and every client of it.

The default service QoS keeps the last 10 samples. Fast DDS sends every response on one reply
topic that all clients' readers match, so each client's reader also receives the other
clients' replies; with 8 busy clients on a 2-core machine a keep-last-10 history dropped about
one reply in a hundred (test/test_load.py; a server-side depth alone still lost 27 of 3200, so
both ends need it). Keeping the last 100 lost none of 8000, at the price of latency when the
clients saturate the cores (p50 0.3 s for 8 client processes x 1000; with the clients as
threads of one process, 8 x 400 took 37 s at depth 10, losing replies, and 190 s at 100). KEEP_ALL was tried too: the writer then blocks while its history is full.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

PREDICT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
