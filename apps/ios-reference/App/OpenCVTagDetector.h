#import <CoreVideo/CoreVideo.h>
#import <Foundation/Foundation.h>

NS_ASSUME_NONNULL_BEGIN

@interface OpenCVTagResult : NSObject
@property(nonatomic) int tagId;
/// 8 numbers: x0 y0 x1 y1 x2 y2 x3 y3, pixels, OpenCV corner order.
@property(nonatomic, copy) NSArray<NSNumber *> *corners;
@end

@interface OpenCVTagDetector : NSObject
/// The largest AprilTag 36h11 in the camera's luma plane, or nil.
+ (nullable OpenCVTagResult *)detectIn:(CVPixelBufferRef)pixelBuffer NS_SWIFT_NAME(detect(in:));
@end

NS_ASSUME_NONNULL_END
