// Wires ARKit VIO, the BLE board, the servers and the check-in flow; publishes what the views draw.
import Foundation
import LocARCore
import SwiftUI
import simd

@MainActor
final class AppModel: ObservableObject {
    struct Status { var tracking = "starting", board = "no board", server = "offline" }
    struct OverlayItem: Identifiable {
        var id: String
        var name: String
        var pCamera: Vector3
        var sigmaM: Double
        var converged: Bool
    }

    @Published var status = Status()
    @Published var overlayItems: [OverlayItem] = []
    @Published var flow = CheckInFlow()
    @Published var flowMessage = ""

    let settings: AppSettings
    let ar = ARSessionController()
    let board = BoardLink()
    let localization: LocalizationClient
    let groundTruth: GroundTruthClient
    let tagDetector: TagDetector = MarkerCornerDetector()
    private var estimates: [String: Locar_V1_PeerEstimate] = [:]
    private var lastVioSent = 0.0

    /// Intrinsics of the on-screen view (portrait), used to place overlays.
    var viewIntrinsics: Intrinsics {
        let size = UIScreen.main.bounds.size
        let scale = UIScreen.main.scale
        // ARKit's wide camera is ~60 deg horizontal in portrait; the view shows the image aspect-filled.
        let fx = Double(size.width * scale) / (2 * tan(30 * Double.pi / 180))
        return Intrinsics(fx: fx, fy: fx, cx: Double(size.width * scale) / 2, cy: Double(size.height * scale) / 2,
                          widthPx: Int(size.width * scale), heightPx: Int(size.height * scale))
    }

    init(settings: AppSettings) {
        self.settings = settings
        localization = LocalizationClient(settings: settings)
        groundTruth = GroundTruthClient(settings: settings)
    }

    func start() {
        ar.onPose = { [weak self] pose in
            Task { @MainActor in self?.handle(pose) }
        }
        board.onDistances = { [weak self] distances, t in
            guard let self else { return }
            for d in distances {
                // Peers are named by their board's 16-bit UWB address, as the SDK's driver does.
                self.localization.send(range: String(format: "0x%04X", d.nodeAddress), distanceM: d.distanceM,
                                       quality: Double(d.quality), timeS: t)
            }
        }
        board.onState = { [weak self] s in Task { @MainActor in self?.status.board = s.rawValue } }
        localization.onState = { [weak self] s in Task { @MainActor in self?.status.server = s } }
        localization.onEstimates = { [weak self] batch in Task { @MainActor in self?.handle(batch) } }
        ar.start()
        board.start()
        Task { await localization.connect(intrinsics: nil) }
        Task { await groundTruth.watchRounds { [weak self] round in Task { @MainActor in self?.handle(round) } } }
    }

    private func handle(_ pose: VioPose) {
        status.tracking = "\(pose.tracking)"
        localization.send(vio: pose)  // 60 Hz: the server keeps every sample for the display's own filter
        refreshOverlays()
        if flow.state == .goToTag, let frame = ar.latestFrame, let k = ar.imageIntrinsics() {
            if let detection = tagDetector.detect(in: frame.capturedImage, intrinsics: k) {
                step(.tagSeen(t: pose.timeS, tagId: detection.tagId, confidence: detection.confidence))
                if flow.state == .submitting { submit(detection, timeS: pose.timeS, intrinsics: k, pose: pose) }
            } else {
                step(.tagLost(t: pose.timeS))
            }
        } else {
            step(.tick(t: pose.timeS))
        }
    }

    private func handle(_ batch: Locar_V1_EstimateBatch) {
        for e in batch.estimates { estimates[e.targetID] = e }
        refreshOverlays()
    }

    /// Re-anchor every teammate with the current camera pose (K * D_O^-1 * V_O, paper 3.4).
    private func refreshOverlays() {
        overlayItems = estimates.values.map { e in
            let p = SIMD3<Double>(e.positionM.x, e.positionM.y, e.positionM.z)
            let c = e.positionCovarianceM2
            let sigma = c.count == 9 ? ((c[0] + c[4] + c[8]) / 3).squareRoot() : 1.0
            return OverlayItem(id: e.targetID, name: e.targetID, pCamera: ar.cameraFrame(ofVioPoint: p),
                               sigmaM: sigma, converged: e.converged)
        }.sorted { $0.id < $1.id }
    }

    private func handle(_ round: Locar_V1_CheckInRound) {
        switch round.state {
        case .open: step(.roundOpened(roundId: round.roundID, instruction: round.instruction, deadlineS: round.closesTimeS))
        case .closed, .cancelled: step(.roundClosed(roundId: round.roundID))
        default: break
        }
    }

    private func step(_ event: FlowEvent) {
        let (next, actions) = flow.step(event)
        flow = next
        for action in actions {
            switch action {
            case .showInstruction: flowMessage = flow.instruction
            case .showAccepted: flowMessage = "Checked in. Wait for the others."
            case .showRejected: flowMessage = "Try again: \(flow.message)"
            case .roundOver: flowMessage = ""
            case .submitCheckIn: flowMessage = "Checking in..."
            }
        }
    }

    private func submit(_ d: TagDetection, timeS: Double, intrinsics k: Intrinsics, pose: VioPose) {
        var c = Locar_V1_CheckIn()
        c.nodeID = settings.nodeId
        c.timeS = timeS
        c.roundID = flow.roundId
        c.tagID = UInt32(d.tagId)
        c.tagFamily = "tag36h11"
        c.confidence = d.confidence
        c.cornersPx = d.cornersPx.map { p in Locar_V1_Vec2.with { $0.x = p.0; $0.y = p.1 } }
        c.intrinsics = .with {
            $0.fxPx = k.fx; $0.fyPx = k.fy; $0.cxPx = k.cx; $0.cyPx = k.cy
            $0.widthPx = UInt32(k.widthPx); $0.heightPx = UInt32(k.heightPx)
        }
        c.vioFromCamera = .with {
            $0.positionM = .with { $0.x = pose.position.x; $0.y = pose.position.y; $0.z = pose.position.z }
            $0.orientation = .with {
                $0.x = pose.orientation.imag.x; $0.y = pose.orientation.imag.y
                $0.z = pose.orientation.imag.z; $0.w = pose.orientation.real
            }
        }
        Task {
            let response = await groundTruth.checkIn(c)
            let accepted = response?.status == .accepted
            step(.submitResult(accepted: accepted, reason: response?.detail ?? "server unreachable"))
        }
    }
}
