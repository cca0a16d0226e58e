"""rosbag2-compatible MCAP bags: writing (:class:`Rosbag2McapWriter`), reading (:class:`BagReader`,
the project's one bag reader) and the interface definitions they carry."""
from ecat_arm.bag.reader import BagReader, RunInfo, TopicInfo
from ecat_arm.bag.writer import BagWriteError, Rosbag2McapWriter

__all__ = ['BagReader', 'BagWriteError', 'Rosbag2McapWriter', 'RunInfo', 'TopicInfo']
