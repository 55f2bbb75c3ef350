#import "OpenCVTagDetector.h"
