%YAML:1.
   cols dt: 640
ima-0
-t