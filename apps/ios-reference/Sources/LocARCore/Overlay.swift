// Overlay math, mirroring locar.overlay in the Python SDK (pinned by TestVectors/overlay.json).
//
// Camera frame = ARKit's: x right, y up, z toward the viewer (the camera looks along -z).
// Pixels: u right, v down, origin top-left, principal point (cx, cy).
import Foundation

public struct Intrinsics: Equatable, Codable {
    public var fx: Double
    public var fy: Double
    public var cx: Double
    public var cy: Double
    public var widthPx: Int
    public var heightPx: Int

    public init(fx: Double, fy: Double, cx: Double, cy: Double, widthPx: Int, heightPx: Int) {
        self.fx = fx; self.fy = fy; self.cx = cx; self.cy = cy
        self.widthPx = widthPx; self.heightPx = heightPx
    }

    /// iPad-class default used by the DPE metric (design.md 4).
    public static let ipad = Intrinsics(fx: 1600, fy: 1600, cx: 960, cy: 720, widthPx: 1920, heightPx: 1440)
}

public struct Vector3: Equatable {
    public var x: Double, y: Double, z: Double
    public init(_ x: Double, _ y: Double, _ z: Double) { self.x = x; self.y = y; self.z = z }
    public var norm: Double { (x * x + y * y + z * z).squareRoot() }
    public static func - (a: Vector3, b: Vector3) -> Vector3 { Vector3(a.x - b.x, a.y - b.y, a.z - b.z) }
    public static func * (s: Double, a: Vector3) -> Vector3 { Vector3(s * a.x, s * a.y, s * a.z) }
    public func dot(_ o: Vector3) -> Double { x * o.x + y * o.y + z * o.z }
    public func cross(_ o: Vector3) -> Vector3 {
        Vector3(y * o.z - z * o.y, z * o.x - x * o.z, x * o.y - y * o.x)
    }
}

public struct Projection: Equatable {
    /// nil when the point is behind the camera plane.
    public var u: Double?
    public var v: Double?
    public var depthM: Double
}

public func project(_ p: Vector3, _ k: Intrinsics) -> Projection {
    let depth = -p.z
    guard depth > 1e-9 else { return Projection(u: nil, v: nil, depthM: depth) }
    return Projection(u: k.cx + k.fx * p.x / depth, v: k.cy - k.fy * p.y / depth, depthM: depth)
}

public struct Placement: Equatable {
    /// true: draw a marker at (u, v); false: an edge arrow at (u, v) pointing along arrowAngleRad
    /// (0 = right, pi/2 = up on screen, counter-clockwise).
    public var onScreen: Bool
    public var u: Double
    public var v: Double
    public var arrowAngleRad: Double?
    public var distanceM: Double
}

public func place(_ p: Vector3, _ k: Intrinsics, marginPx: Double = 32) -> Placement {
    let distance = p.norm
    let proj = project(p, k)
    let loU = marginPx, hiU = Double(k.widthPx) - marginPx
    let loV = marginPx, hiV = Double(k.heightPx) - marginPx
    if let u = proj.u, let v = proj.v, proj.depthM > 0, u >= loU, u <= hiU, v >= loV, v <= hiV {
        return Placement(onScreen: true, u: u, v: v, arrowAngleRad: nil, distanceM: distance)
    }
    // Screen direction toward the teammate from its lateral components; continuous behind the camera.
    var dx = p.x
    let dy = p.y
    if abs(dx) < 1e-12 && abs(dy) < 1e-12 { dx = 1 }
    let angle = atan2(dy, dx)
    let ux = cos(angle), uy = -sin(angle)
    var candidates: [Double] = []
    if ux > 1e-12 { candidates.append((hiU - k.cx) / ux) }
    if ux < -1e-12 { candidates.append((loU - k.cx) / ux) }
    if uy > 1e-12 { candidates.append((hiV - k.cy) / uy) }
    if uy < -1e-12 { candidates.append((loV - k.cy) / uy) }
    let s = candidates.filter { $0 >= 0 }.min() ?? 0
    return Placement(onScreen: false, u: k.cx + s * ux, v: k.cy + s * uy, arrowAngleRad: angle, distanceM: distance)
}

/// Display-proportional error (design.md 4) with the camera turned to look at the true target.
public func displayProportionalError(est: Vector3, truth: Vector3, fxPx: Double = 1600, widthPx: Double = 1920) -> Double? {
    let dist = truth.norm
    guard dist > 1e-9 else { return nil }
    let back = (-1.0 / dist) * truth
    let upHint = abs(back.y) < 0.99 ? Vector3(0, 1, 0) : Vector3(1, 0, 0)
    var right = upHint.cross(back)
    right = (1.0 / right.norm) * right
    let up = back.cross(right)
    let e = est - truth
    let ex = e.dot(right), ey = e.dot(up)
    let epsZ = -e.dot(back)  // along the viewing direction, positive away from the camera
    let denom = abs(dist + epsZ)
    guard denom > 1e-9 else { return .infinity }
    return (ex * ex + ey * ey).squareRoot() / denom * fxPx / widthPx
}
