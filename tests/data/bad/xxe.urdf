<?xml version="1.0"?>
<!DOCTYPE robot [
  <!ENTITY secret SYSTEM "../../../../etc/hostname">
]>
<robot name="&secret;">
  <link name="base"/>
</robot>
