"""rosbag2 bags of the push system: message types, a flushing writer and a tolerant reader (pure).

No rclpy here: the recorder and player nodes (``recorder_node``, ``bag_player``) and the data set
(``push_models.dataset``) share this package. One module per job:

* :mod:`~push_models.bags.msgtypes`: rosbags typestores that know the installed project
  interfaces, and that decode a bag from its own embedded definitions.
* :mod:`~push_models.bags.writer`: :class:`BagWriter` (rosbags' ``Writer``, rosbag2 version 9,
  MCAP or sqlite3), flushable so a killed recorder loses little, and splittable by size or time.
* :mod:`~push_models.bags.reader`: :func:`open_bag`, a closed bag through rosbags' ``Reader``, a
  bag that was not closed file by file, as far as it can be read, saying so.
* :mod:`~push_models.bags.mcap_salvage`: an MCAP file without footer, or truncated, read with the
  ``mcap`` library up to its last complete record.
* :mod:`~push_models.bags.layout`: where the data files of a bag, or the bags of a folder, are.

The names below are the package's interface; import them from ``push_models.bags``.
"""
from push_models.bags.errors import BagError
from push_models.bags.layout import expand_bag_paths, find_data_files, is_bag
from push_models.bags.msgtypes import (
    installed_msg_file,
    project_msgtypes,
    project_typestore,
    reader_typestore,
    register_installed_types,
    types_from_msgdef,
)
from push_models.bags.reader import OpenedBag, TopicInfo, open_bag
from push_models.bags.writer import COMPRESSIONS, STORAGES, BagWriter, check_storage, qos_record

__all__ = ["COMPRESSIONS", "STORAGES", "BagError", "BagWriter", "OpenedBag", "TopicInfo",
           "check_storage", "expand_bag_paths", "find_data_files", "installed_msg_file",
           "is_bag", "open_bag", "project_msgtypes", "project_typestore", "qos_record",
           "reader_typestore", "register_installed_types", "types_from_msgdef"]
