#import "OpenCVTagDetector.h"

#import <opencv2/core.hpp>
#import <opencv2/objdetect/aruco_detector.hpp>

@implementation OpenCVTagResult
@end

@implementation OpenCVTagDetector

+ (OpenCVTagResult *)detectIn:(CVPixelBufferRef)pixelBuffer {
    // ARKit frames are bi-planar YCbCr; plane 0 is the full-resolution luma image.
    CVPixelBufferLockBaseAddress(pixelBuffer, kCVPixelBufferLock_ReadOnly);
    void *base = CVPixelBufferGetBaseAddressOfPlane(pixelBuffer, 0);
    size_t width = CVPixelBufferGetWidthOfPlane(pixelBuffer, 0);
    size_t height = CVPixelBufferGetHeightOfPlane(pixelBuffer, 0);
    size_t stride = CVPixelBufferGetBytesPerRowOfPlane(pixelBuffer, 0);
    cv::Mat gray((int)height, (int)width, CV_8UC1, base, stride);

    static cv::aruco::ArucoDetector detector(cv::aruco::getPredefinedDictionary(cv::aruco::DICT_APRILTAG_36h11));
    std::vector<std::vector<cv::Point2f>> corners;
    std::vector<int> ids;
    detector.detectMarkers(gray, corners, ids);
    CVPixelBufferUnlockBaseAddress(pixelBuffer, kCVPixelBufferLock_ReadOnly);
    if (ids.empty()) return nil;

    size_t best = 0;
    double bestArea = 0;
    for (size_t i = 0; i < ids.size(); ++i) {
        double area = cv::contourArea(corners[i]);
        if (area > bestArea) { bestArea = area; best = i; }
    }
    OpenCVTagResult *result = [OpenCVTagResult new];
    result.tagId = ids[best];
    NSMutableArray<NSNumber *> *flat = [NSMutableArray arrayWithCapacity:8];
    for (const auto &p : corners[best]) { [flat addObject:@(p.x)]; [flat addObject:@(p.y)]; }
    result.corners = flat;
    return result;
}

@end
