// Draws teammates: a marker with name, distance and an uncertainty ring when on screen, an arrow on
// the screen edge when not. Placement comes from LocARCore.place (the same math as the SDK).
import ARKit
import LocARCore
import SwiftUI

struct OverlayView: View {
    let teammates: [AppModel.OverlayItem]
    let intrinsics: Intrinsics

    var body: some View {
        Canvas { context, size in
            let scale = size.width / CGFloat(intrinsics.widthPx)
            for t in teammates {
                let pl = place(t.pCamera, intrinsics, marginPx: 48)
                let point = CGPoint(x: pl.u * scale, y: pl.v * scale)
                let label = Text("\(t.name)  \(String(format: "%.1f m", pl.distanceM))")
                    .font(.caption.bold()).foregroundColor(.white)
                if pl.onScreen {
                    // Ring radius: 1-sigma position uncertainty projected at the teammate's depth.
                    let depth = max(-t.pCamera.z, 0.1)
                    let r = max(8, CGFloat(intrinsics.fx * t.sigmaM / depth) * scale)
                    let ring = Path(ellipseIn: CGRect(x: point.x - r, y: point.y - r, width: 2 * r, height: 2 * r))
                    context.stroke(ring, with: .color(t.converged ? .green : .orange), lineWidth: 2)
                    context.fill(Path(ellipseIn: CGRect(x: point.x - 5, y: point.y - 5, width: 10, height: 10)), with: .color(.green))
                    context.draw(label, at: CGPoint(x: point.x, y: point.y - r - 12))
                } else if let angle = pl.arrowAngleRad {
                    var arrow = Path()
                    let back = CGPoint(x: point.x - 30 * cos(angle), y: point.y + 30 * sin(angle))
                    arrow.move(to: back)
                    arrow.addLine(to: point)
                    context.stroke(arrow, with: .color(.orange), style: StrokeStyle(lineWidth: 4, lineCap: .round))
                    context.draw(label, at: CGPoint(x: back.x, y: back.y - 14))
                }
            }
        }
    }
}

struct ARCameraView: UIViewRepresentable {
    let session: ARSession

    func makeUIView(context: Context) -> ARSCNView {
        let view = ARSCNView()
        view.session = session
        view.automaticallyUpdatesLighting = true
        return view
    }

    func updateUIView(_ uiView: ARSCNView, context: Context) {}
}

struct CheckInBanner: View {
    @EnvironmentObject var model: AppModel

    var body: some View {
        if model.flow.state != .idle {
            VStack(spacing: 6) {
                Text(model.flow.state == .checkedIn ? "Checked in" : "Check-in round").font(.headline)
                Text(model.flowMessage).font(.subheadline).multilineTextAlignment(.center)
                if model.flow.state == .goToTag {
                    Text("Point the camera at the tag and hold still").font(.caption)
                }
            }
            .padding()
            .frame(maxWidth: .infinity)
            .background(.regularMaterial, in: RoundedRectangle(cornerRadius: 12))
        }
    }
}
