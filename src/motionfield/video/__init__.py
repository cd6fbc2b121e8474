"""RGBD videos: the typed :class:`Video`, the project and authors' formats, crops with K updated."""
from motionfield.video.errors import VideoFileMissingError, VideoFormatError
from motionfield.video.io import (
    find_videos,
    load_video,
    read_authors_video,
    read_video,
    write_video,
)
from motionfield.video.ops import center_crop_box, crop_resize_video, map_points, select_frames
from motionfield.video.types import Video

__all__ = [
    "Video", "VideoFormatError", "VideoFileMissingError", "write_video", "read_video", "read_authors_video",
    "load_video", "find_videos", "crop_resize_video", "select_frames", "center_crop_box", "map_points",
]
