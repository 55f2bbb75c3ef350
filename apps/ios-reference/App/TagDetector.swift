// On-device AprilTag 36h11 detection for check-ins.
//
// The detector itself is OpenCV's ArUco module (objdetect, DICT_APRILTAG_36h11) reached through the
// Objective-C++ bridge in OpenCVTagDetector.mm; opencv2.framework is linked by project.yml. Corners
// are reported in OpenCV's convention (pixel centres at integer coordinates, order top-left,
// top-right, bottom-right, bottom-left of the printed tag), which is what the ground-truth server
// expects (docs/protocol.md).
import CoreVideo
import Foundation
import LocARCore

struct TagDetection {
    var tagId: Int
    var cornersPx: [(Double, Double)]
    /// 0..1 from the detector's decision margin and the tag's size in the image.
    var confidence: Double
}

protocol TagDetector {
    func detect(in pixelBuffer: CVPixelBuffer, intrinsics: Intrinsics) -> TagDetection?
}

final class MarkerCornerDetector: TagDetector {
    /// Tags smaller than this (side, pixels) give poses too noisy for ground truth.
    let minSidePx: Double = 60

    func detect(in pixelBuffer: CVPixelBuffer, intrinsics: Intrinsics) -> TagDetection? {
        guard let raw = OpenCVTagDetector.detect(in: pixelBuffer) else { return nil }
        let corners = (0..<4).map { (Double(raw.corners[2 * $0].doubleValue), Double(raw.corners[2 * $0 + 1].doubleValue)) }
        let side = zip(corners, corners.dropFirst() + [corners[0]])
            .map { hypot($0.0 - $1.0, $0.1 - $1.1) }.min() ?? 0
        let confidence = max(0, min(1, side / (2 * minSidePx)))
        return TagDetection(tagId: Int(raw.tagId), cornersPx: corners, confidence: confidence)
    }
}
