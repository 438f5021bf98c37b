"""Image sequences at the render's frame, as Blender and Cycles resolve them: the frame
number an Image Texture node's image user gives at a scene frame, the file of that number,
and the identity of that file (so a Texture is read again only when it changes).

Cycles (blender/shader.cpp) calls BKE_image_user_frame_calc with the scene's frame for
every image user, whether or not its Auto Refresh is on, and loads the file of that frame
itself (image_user_file_path). Lumina computes the same number here rather than reading
image_user.frame_current, which Blender does not update for a background render.
"""

import os
from collections import namedtuple

# number: the image's frame number; path: its file; stamp: (size, mtime_ns), None if the
# file does not exist.
FrameFile = namedtuple("FrameFile", "number path stamp")


def sequence_frame(scene_frame, frame_start, frame_duration, frame_offset, cyclic):
    """BKE_image_user_frame_get (blenkernel/intern/image.cc): the scene frame relative to
    the user's Start Frame, wrapped into [1, duration] when cyclic, else clamped to
    [0, duration], then offset by the user's Offset."""
    if frame_duration == 0:
        return 0
    number = scene_frame - frame_start + 1
    if cyclic:
        number %= frame_duration
        if number == 0:
            number = frame_duration
    number = min(max(number, 0), frame_duration)
    return number + frame_offset


def sequence_path(filepath, number):
    """The file of frame `number` of the sequence one of whose files is `filepath`: the
    last run of digits of the file name before its extension replaced by the number,
    zero-padded to as many digits (BLI_path_sequence_decode / encode)."""
    directory, name = os.path.split(filepath)
    stem, extension = os.path.splitext(name)
    end = len(stem)
    while end > 0 and not stem[end - 1].isdigit():
        end -= 1
    start = end
    while start > 0 and stem[start - 1].isdigit():
        start -= 1
    if start == end:
        return filepath
    digits = f"{number:0{end - start}d}"
    return os.path.join(directory, stem[:start] + digits + stem[end:] + extension)


def frame_file(image, image_user, scene_frame):
    """The FrameFile a SEQUENCE image's node reads at `scene_frame`."""
    number = sequence_frame(scene_frame, image_user.frame_start, image_user.frame_duration,
                            image_user.frame_offset, image_user.use_cyclic)
    path = sequence_path(image.filepath_from_user(), number)
    try:
        status = os.stat(path)
        stamp = (status.st_size, status.st_mtime_ns)
    except OSError:
        stamp = None
    return FrameFile(number, path, stamp)
