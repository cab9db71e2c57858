"""A stereo rig as cv2.FileStorage writes it (YAML or XML by the file's extension), shared by
rectify_ref.py and rectify_scene.py."""
import numpy as np
import cv2


def write_rig(path, matrices, width, height, size_key="imageSize", size_shape=None):
    """Write `matrices` ((key, array) pairs: K1 D1 K2 D2 R T) and the image size: a [w, h]
    sequence, or with size_shape ((1, 2) or (2, 1)) a numpy array, which FileStorage stores as an
    !!opencv-matrix under size_key."""
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
    for k, v in matrices:
        fs.write(k, v)
    if size_shape is None:
        fs.startWriteStruct(size_key, cv2.FileNode_SEQ | cv2.FileNode_FLOW)
        fs.write("", width)
        fs.write("", height)
        fs.endWriteStruct()
    else:
        fs.write(size_key, np.array([width, height], dtype=np.int32).reshape(size_shape))
    fs.release()
