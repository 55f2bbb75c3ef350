// Captures ARKit VIO: the camera pose in ARKit's world frame (gravity-aligned, y up: exactly LocAR's
// VIO frame convention) at the frame rate (60 Hz), with the tracking state.
import ARKit
import Foundation
import LocARCore
import simd

struct VioPose {
    var timeS: Double
    var position: SIMD3<Double>
    var orientation: simd_quatd  // rotation camera -> VIO frame
    var tracking: Locar_V1_TrackingState
}

final class ARSessionController: NSObject, ARSessionDelegate {
    let session = ARSession()
    var onPose: ((VioPose) -> Void)?
    private(set) var latestFrame: ARFrame?
    private(set) var cameraFromVio: simd_double4x4 = matrix_identity_double4x4
    /// Session clock = Unix time: ARKit's timestamps are seconds since boot, shifted once.
    private let uptimeToSessionClock = Date().timeIntervalSince1970 - ProcessInfo.processInfo.systemUptime
    private var lastTransform: simd_float4x4?

    func start() {
        let config = ARWorldTrackingConfiguration()
        config.worldAlignment = .gravity  // y up against gravity, arbitrary yaw: the VIO frame
        session.delegate = self
        session.run(config)
    }

    func session(_ session: ARSession, didUpdate frame: ARFrame) {
        latestFrame = frame
        let t = frame.camera.transform
        cameraFromVio = simd_inverse(simd_double4x4(t))
        let state: Locar_V1_TrackingState
        switch frame.camera.trackingState {
        case .normal: state = .normal
        case .limited(.relocalizing): state = .relocalized
        case .limited: state = .limited
        case .notAvailable: state = .notAvailable
        }
        lastTransform = t
        let pose = VioPose(
            timeS: frame.timestamp + uptimeToSessionClock,
            position: SIMD3<Double>(Double(t.columns.3.x), Double(t.columns.3.y), Double(t.columns.3.z)),
            orientation: simd_quatd(simd_double4x4(t)),
            tracking: state)
        onPose?(pose)
    }

    /// Intrinsics of the captured image (landscape sensor orientation, pixels).
    func imageIntrinsics() -> Intrinsics? {
        guard let frame = latestFrame else { return nil }
        let k = frame.camera.intrinsics
        let size = frame.camera.imageResolution
        return Intrinsics(fx: Double(k[0][0]), fy: Double(k[1][1]), cx: Double(k[2][0]), cy: Double(k[2][1]),
                          widthPx: Int(size.width), heightPx: Int(size.height))
    }

    /// A teammate's estimate (display VIO frame) in the camera frame *now*: V_D = D_O^-1 V_O.
    /// Re-evaluated at the display rate with the latest camera pose, so overlays stay anchored between
    /// estimate updates (the server's `position_in_camera_m` is already ~100 ms old when it arrives).
    func cameraFrame(ofVioPoint p: SIMD3<Double>) -> Vector3 {
        let q = cameraFromVio * SIMD4<Double>(p.x, p.y, p.z, 1)
        return Vector3(q.x, q.y, q.z)
    }
}

extension simd_double4x4 {
    init(_ m: simd_float4x4) {
        self.init(columns: (
            SIMD4<Double>(m.columns.0), SIMD4<Double>(m.columns.1),
            SIMD4<Double>(m.columns.2), SIMD4<Double>(m.columns.3)))
    }
}
