# V4L2 capture devices (mmap streaming); needs only <linux/videodev2.h>.
if(ALIGND_WITH_V4L2)
  include(CheckIncludeFileCXX)
  check_include_file_cxx(linux/videodev2.h ALIGND_HAVE_VIDEODEV2_H)
  if(ALIGND_HAVE_VIDEODEV2_H)
    add_library(alignd_driver_v4l2 STATIC v4l2_source.cpp pixel_unpack.cpp)
    add_library(alignd::driver_v4l2 ALIAS alignd_driver_v4l2)
    target_link_libraries(alignd_driver_v4l2 PUBLIC alignd::source_api alignd::core alignd::trigger_log opencv_core
                          PRIVATE Threads::Threads)
    alignd_set_warnings(alignd_driver_v4l2)
  endif()
endif()
