"""The YOLOv8-seg backend: decoding on a hand-made output with a known answer, and real ONNX
loading and inference on a tiny network with random weights built here (no download)."""

import numpy as np
import pytest

from rearrange_drake.perception.yolo import (COCO_CLASSES, Letterbox, YoloError, YoloSegmenter,
                                             decode, letterbox, nms)

FORK, APPLE = COCO_CLASSES.index("fork"), COCO_CLASSES.index("apple")


def _anchor(cx, cy, w, h, class_id, score, coeff0):
    row = np.zeros(4 + 80 + 32)
    row[:4] = cx, cy, w, h
    row[4 + class_id] = score
    row[4 + 80] = coeff0
    return row


def test_decode_known_answer():
    output0 = np.stack([_anchor(32, 32, 20, 10, FORK, 0.9, 10.0),
                        _anchor(33, 32, 20, 10, FORK, 0.8, 10.0),  # a duplicate: suppressed
                        _anchor(10, 10, 8, 8, APPLE, 0.3, 10.0)]).T[None]  # below confidence
    protos = -np.ones((1, 32, 16, 16))
    protos[0, 0, 4:12, 4:12] = 1.0  # prototype 0 is "on" over input pixels 16..48
    dets = decode(output0, protos, Letterbox(1.0, 0, 0, 64), (64, 64), conf=0.5)
    assert len(dets) == 1
    d = dets[0]
    assert d.class_id == FORK and d.score == pytest.approx(0.9)
    np.testing.assert_allclose(d.box, [22, 27, 42, 37])
    ys, xs = np.nonzero(d.mask)
    # The mask: prototype region cropped to the box (prototype cells of 4 px).
    assert d.mask.shape == (64, 64)
    assert xs.min() >= 18 and xs.max() <= 45 and ys.min() >= 22 and ys.max() <= 41
    assert d.mask[32, 32] and not d.mask[5, 5]


def test_decode_undoes_the_letterbox():
    frame_in = np.zeros((480, 640, 3), np.uint8)
    _, frame = letterbox(frame_in, 640)
    assert frame.pad_y == 80 and frame.pad_x == 0 and frame.scale == 1.0
    output0 = np.stack([_anchor(320, 320, 100, 40, FORK, 0.9, 10.0)]).T[None]
    protos = np.ones((1, 32, 160, 160))
    det = decode(output0, protos, frame, frame_in.shape)[0]
    np.testing.assert_allclose(det.box, [270, 220, 370, 260])  # 320 - 80 pad on y
    assert det.mask.shape == (480, 640) and det.mask[240, 320] and not det.mask[100, 320]


def test_decode_rejects_a_wrong_layout():
    with pytest.raises(YoloError, match="rows per anchor"):
        decode(np.zeros((1, 50, 10)), np.zeros((1, 32, 16, 16)), Letterbox(1, 0, 0, 64), (64, 64))


def test_nms_is_per_class():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [0, 0, 10, 10.0]])
    keep = nms(boxes, np.array([0.9, 0.8, 0.7]), np.array([1, 1, 2]), 0.5)
    assert keep == [0, 2]


def _tiny_model(path, size=64):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper
    rng = np.random.default_rng(0)
    w0 = rng.normal(0, 0.05, (116, 3, 8, 8)).astype(np.float32)
    w1 = rng.normal(0, 0.05, (32, 3, 4, 4)).astype(np.float32)
    n = (size // 8) ** 2
    nodes = [
        helper.make_node("Conv", ["images", "w0"], ["c0"], kernel_shape=[8, 8], strides=[8, 8]),
        helper.make_node("Reshape", ["c0", "shape0"], ["output0"]),
        helper.make_node("Conv", ["images", "w1"], ["output1"], kernel_shape=[4, 4],
                         strides=[4, 4]),
    ]
    graph = helper.make_graph(
        nodes, "tiny_yolov8_seg",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, size, size])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 116, n]),
         helper.make_tensor_value_info("output1", TensorProto.FLOAT, [1, 32, size // 4,
                                                                       size // 4])],
        [numpy_helper.from_array(w0, "w0"), numpy_helper.from_array(w1, "w1"),
         numpy_helper.from_array(np.array([1, 116, n], np.int64), "shape0")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def test_tiny_network_loads_and_runs(tmp_path):
    pytest.importorskip("onnxruntime")
    path = tmp_path / "tiny.onnx"
    _tiny_model(path)
    seg = YoloSegmenter(path, conf=0.0)
    assert seg.size == 64
    rng = np.random.default_rng(1)
    image = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    dets = seg.infer(image)
    assert dets, "a random network with confidence 0 still proposes boxes"
    for d in dets:
        assert d.mask.shape == (48, 64) and 0 <= d.class_id < 80
    # segment() keeps catalogue classes only.
    for d in seg.segment(image):
        assert d.label in ("fork", "knife", "spoon", "apple", "orange", "banana", "cup",
                           "mouse", "remote", "scissors", "cell phone", "book")


def test_missing_or_bad_weights_are_clear_errors(tmp_path):
    with pytest.raises(YoloError, match="no such weights file"):
        YoloSegmenter(tmp_path / "absent.onnx")
    pytest.importorskip("onnxruntime")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(YoloError, match="not a loadable ONNX model"):
        YoloSegmenter(bad)
