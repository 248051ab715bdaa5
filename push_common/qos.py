"""The QoS profiles every node of the graph shares.

``LATCHED``: the last message of a topic is kept for late subscribers (goals, model info,
waypoints, status, world description): depth 1, reliable, transient local.

``PREDICT_QOS``, the QoS of the PredictPush service, for the model server and every client of it.

The default service QoS keeps the last 10 samples. Fast DDS sends every response on one reply
topic that all clients' readers match, so each client's reader also receives the other
clients' replies; with 8 busy clients on a 2-core machine a keep-last-10 history dropped about
one reply in a hundred (test/graph/test_load.py; a server-side depth alone still lost some, so
both ends need it). Keeping the last 100 lost none, at the price of latency when the clients
saturate the cores (bench/RESULTS.md, "Under load"). KEEP_ALL was tried too: the writer then
blocks while its history is full.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

PREDICT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
