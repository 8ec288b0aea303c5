"""Flight-log ingest: every supported format to the canonical frame of hil.recording.schema.

``load_flight(path, profile=None, kind=None) -> IngestedFlight`` is the entry point. Formats:
our MCAP recordings (``mcap-hil``), PX4 ULog (``ulog``), ArduPilot DataFlash (``dataflash``),
MAVLink telemetry logs (``tlog``), ROS 1 bags (``rosbag1``), rosbag2 recordings and ROS 2
MCAP files (``rosbag2``), Qualisys QTM TSV exports (``qtm-tsv``) and pose text files
(``pose-txt``). The raw parsers (``read_ulog``, ``read_dataflash``, ``read_tlog``,
``read_rosbag``, ``read_qtm_tsv``, ``read_pose_txt``) return the format's own tables.
"""

from analysis.ingest.build import IngestedFlight
from analysis.ingest.detect import KINDS, detect_kind
from analysis.ingest.errors import IngestError, IngestWarning, require_topic
from analysis.ingest.flight import load_flight
from analysis.ingest.mavlink import read_dataflash, read_tlog
from analysis.ingest.mocap import read_pose_txt, read_qtm_tsv
from analysis.ingest.profile import DerivativeSettings, Profile, WinchSettings, load_profile
from analysis.ingest.raw import RawLog
from analysis.ingest.rosbag import read_rosbag
from analysis.ingest.ulog import read_ulog

__all__ = [
    "KINDS",
    "DerivativeSettings",
    "IngestError",
    "IngestWarning",
    "IngestedFlight",
    "Profile",
    "RawLog",
    "WinchSettings",
    "detect_kind",
    "load_flight",
    "load_profile",
    "read_dataflash",
    "read_pose_txt",
    "read_qtm_tsv",
    "read_rosbag",
    "read_tlog",
    "read_ulog",
    "require_topic",
]
