<?xml version="1.0" encoding="utf-8"?>
<ModelMetadata version="1">
	<SRS>ENU:40.1097,113.1225,1150.5</SRS>
	<SRSOrigin>0,0,0</SRSOrigin>
</ModelMetadata>
