// LocAR reference app: ARKit VIO + a paired MDEK1001 board over BLE, streamed to `locar serve`;
// teammates drawn as overlays; guided AprilTag check-ins for ground truth.
import SwiftUI

@main
struct LocARApp: App {
    @StateObject private var model = AppModel(settings: .fromDefaults())

    var body: some Scene {
        WindowGroup {
            ContentView()
                .environmentObject(model)
                .onAppear { model.start() }
        }
    }
}

struct ContentView: View {
    @EnvironmentObject var model: AppModel

    var body: some View {
        ZStack {
            ARCameraView(session: model.ar.session)
                .ignoresSafeArea()
            OverlayView(teammates: model.overlayItems, intrinsics: model.viewIntrinsics)
                .ignoresSafeArea()
                .allowsHitTesting(false)
            VStack {
                StatusBar(status: model.status)
                Spacer()
                CheckInBanner()
            }
            .padding()
        }
    }
}

struct StatusBar: View {
    let status: AppModel.Status

    var body: some View {
        HStack(spacing: 12) {
            Label(status.tracking, systemImage: "camera.viewfinder")
            Label(status.board, systemImage: "dot.radiowaves.left.and.right")
            Label(status.server, systemImage: "network")
        }
        .font(.caption)
        .padding(8)
        .background(.ultraThinMaterial, in: Capsule())
    }
}
